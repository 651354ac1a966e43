"""How well each analytic score predicts the dynamic hold test, over the executed grasps of one run.

For every sample whose nominal grasp was hold-tested and whose simulation ran (`hold_tested` and no
`hold_failure`), each analytic score is a predictor of `held`:

- `simox_force_closure`, `simox_quality`: the Simox protocol's nominal decision and quality;
- `classical_epsilon`, `soft_epsilon`: the Ferrari–Canny epsilon under hard and soft contacts
  (0 when not force closure, as the records hold them);
- `robustness`: the headline protocol's force-closure rate over the displaced copies;
- `nominal_force_closure`: the headline protocol's nominal decision.

Each gets the ROC AUC (the probability that a held grasp scores above a dropped one, ties counting
½: the Mann–Whitney statistic) with a 95 % percentile bootstrap interval over the samples
(`n_boot` resamples from `numpy.random.default_rng(seed)`; resamples with only one outcome are
skipped and counted), its ROC curve (`roc`: the points (FPR, TPR) of "held when the score is at
least the threshold", thresholds from the highest score down, starting at (0, 0) with threshold None;
points on a straight segment between two kept ones are dropped, so the curve is exact with fewer
points; rounded to 6 digits) and the confusion table of nominal force closure against holding. Scores
a run did not record (a protocol it did not score) are left out by name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: (key, label, how to read it from a record), in the order of the report.
PREDICTORS: tuple[tuple[str, str], ...] = (
    ("simox_force_closure", "Simox force closure (nominal)"),
    ("simox_quality", "Simox quality"),
    ("classical_epsilon", "classical ε"),
    ("soft_epsilon", "soft ε"),
    ("robustness", "robustness rate over displaced copies (headline protocol)"),
    ("nominal_force_closure", "nominal force closure (headline protocol)"),
)


def roc_auc(scores, labels) -> float | None:
    """ROC AUC of `scores (n,)` (higher = predicts 1) against `labels (n,)` bool: the Mann–Whitney
    U / (n₁·n₀) with average ranks for ties. None when either class is empty."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    n1, n0 = int(y.sum()), int((~y).sum())
    if n1 == 0 or n0 == 0:
        return None
    from scipy.stats import rankdata

    r = rankdata(s)
    return float((r[y].sum() - n1 * (n1 + 1) / 2.0) / (n1 * n0))


def roc_auc_reference(scores, labels) -> float | None:
    """The same AUC by counting every (held, dropped) pair: 1 if the held one scores higher, ½ if equal
    (O(n₁·n₀); the reference `roc_auc` is tested against)."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    pos, neg = s[y], s[~y]
    if not len(pos) or not len(neg):
        return None
    d = pos[:, None] - neg[None, :]
    return float(((d > 0).sum() + 0.5 * (d == 0).sum()) / d.size)


def roc_curve(scores, labels) -> dict[str, list]:
    """The ROC curve of `scores (n,)` against `labels (n,)` bool: `{"thresholds", "fpr", "tpr"}`, one
    entry per distinct score from the highest down (the point of "predicted held when score >= t"),
    after a first point (0, 0) with threshold None; collinear interior points are dropped. FPR (TPR) is
    0 throughout when there is no dropped (held) grasp."""
    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    order = np.argsort(-s, kind="mergesort")
    s, y = s[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1] if len(s) else np.array([], dtype=int)
    tps = np.r_[0, np.cumsum(y)[last]].astype(np.float64)
    fps = np.r_[0, np.cumsum(~y)[last]].astype(np.float64)
    thr = [None] + [float(s[i]) for i in last]
    if len(tps) > 2:
        keep = np.r_[True, np.logical_or(np.diff(fps, 2), np.diff(tps, 2)), True]
        tps, fps = tps[keep], fps[keep]
        thr = [t for t, k in zip(thr, keep) if k]
    n1, n0 = float(y.sum()), float((~y).sum())
    tpr = tps / n1 if n1 else np.zeros_like(tps)
    fpr = fps / n0 if n0 else np.zeros_like(fps)
    return {"thresholds": [None if t is None else round(t, 6) for t in thr],
            "fpr": [round(float(v), 6) for v in fpr], "tpr": [round(float(v), 6) for v in tpr]}


def bootstrap_auc(scores, labels, *, n_boot: int = 1000, seed: int = 0) -> dict[str, Any]:
    """`{"auc", "ci": [lo, hi], "n", "held", "boot_skipped"}`: the AUC and its 95 % percentile interval
    over `n_boot` resamples (with replacement) of the samples, `default_rng(seed)`."""
    from scipy.stats import rankdata

    s = np.asarray(scores, dtype=np.float64)
    y = np.asarray(labels, dtype=bool)
    n = len(s)
    out: dict[str, Any] = {"auc": roc_auc(s, y), "ci": [None, None], "n": n, "held": int(y.sum()), "boot_skipped": 0}
    if out["auc"] is None:
        out["boot_skipped"] = int(n_boot)
        return out
    idx = np.random.default_rng(seed).integers(0, n, size=(int(n_boot), n))
    S, Y = s[idx], y[idx]
    n1 = Y.sum(axis=1)
    n0 = n - n1
    R = rankdata(S, axis=1)
    ok = (n1 > 0) & (n0 > 0)
    auc = ((R * Y).sum(axis=1)[ok] - n1[ok] * (n1[ok] + 1) / 2.0) / (n1[ok] * n0[ok])
    out["boot_skipped"] = int((~ok).sum())
    if len(auc):
        lo, hi = np.percentile(auc, [2.5, 97.5])
        out["ci"] = [float(lo), float(hi)]
    return out


def _predictor_values(rec: dict[str, Any]) -> dict[str, float]:
    per = rec.get("protocols") or {}
    out: dict[str, float] = {}
    if "simox" in per:
        out["simox_force_closure"] = float(bool(per["simox"].get("force_closure")))
        out["simox_quality"] = float(per["simox"].get("quality") or 0.0)
    if "classical" in per:
        out["classical_epsilon"] = float(per["classical"].get("quality") or 0.0)
    if "soft" in per:
        out["soft_epsilon"] = float(per["soft"].get("quality") or 0.0)
    out["robustness"] = float(rec.get("robustness") or 0.0)
    out["nominal_force_closure"] = float(bool(rec.get("force_closure")))
    return out


def agreement(records: list[dict], *, n_boot: int = 1000, seed: int = 0, hand: str | None = None,
              headline: str | None = None) -> dict[str, Any]:
    """The agreement table of one run's records (see the module docstring)."""
    tested = [r for r in records if r.get("hold_tested")]
    used = [r for r in tested if not r.get("hold_failure")]
    y = np.array([bool(r.get("held")) for r in used], dtype=bool)
    values = [_predictor_values(r) for r in used]
    rows = []
    for key, label in PREDICTORS:
        if not values or any(key not in v for v in values):
            continue
        scores = [v[key] for v in values]
        b = bootstrap_auc(scores, y, n_boot=n_boot, seed=seed)
        rows.append({"predictor": key, "label": label, **b, "roc": roc_curve(scores, y)})
    fc = np.array([bool(r.get("force_closure")) for r in used], dtype=bool)
    confusion = {"fc_held": int((fc & y).sum()), "fc_dropped": int((fc & ~y).sum()),
                 "no_fc_held": int((~fc & y).sum()), "no_fc_dropped": int((~fc & ~y).sum())}
    return {"hand": hand, "headline_protocol": headline, "samples": len(records), "hold_tested": len(tested),
            "diverged": len(tested) - len(used), "used": len(used), "held": int(y.sum()),
            "bootstrap": {"n_boot": int(n_boot), "seed": int(seed), "interval": "95 % percentile"},
            "predictors": rows, "confusion_force_closure_vs_hold": confusion}


def markdown(table: dict[str, Any], title: str = "Agreement of the analytic scores with the hold test") -> str:
    def f(x):
        return "–" if x is None else f"{x:.3f}"

    lines = [f"# {title}", "",
             f"Hand `{table['hand']}`, headline protocol `{table['headline_protocol']}`. {table['used']} executed "
             f"grasps hold-tested ({table['held']} held; {table['diverged']} simulations diverged, left out) of "
             f"{table['samples']} samples. ROC AUC of each score as a predictor of holding (0.5 = chance), "
             f"{table['bootstrap']['interval']} bootstrap interval over {table['bootstrap']['n_boot']} resamples "
             f"(seed {table['bootstrap']['seed']}). docs/physics.md explains the test.", "",
             "| score | ROC AUC | 95 % CI |", "|---|---:|---|"]
    for r in table["predictors"]:
        lines.append(f"| {r['label']} | {f(r['auc'])} | [{f(r['ci'][0])}, {f(r['ci'][1])}] |")
    c = table["confusion_force_closure_vs_hold"]
    lines += ["", "Nominal force closure (headline protocol) against the hold test:", "",
              "| | held | dropped |", "|---|---:|---:|",
              f"| force closure | {c['fc_held']} | {c['fc_dropped']} |",
              f"| no force closure | {c['no_fc_held']} | {c['no_fc_dropped']} |", ""]
    return "\n".join(lines)


def write_agreement(folder: Path, records: list[dict], *, n_boot: int = 1000, seed: int = 0,
                    hand: str | None = None, headline: str | None = None) -> dict[str, Path]:
    """`folder/agreement.json` and `agreement.md` of a run's records."""
    from graspbench.io import atomic_write_json, atomic_write_text

    table = agreement(records, n_boot=n_boot, seed=seed, hand=hand, headline=headline)
    return {"agreement": atomic_write_json(Path(folder) / "agreement.json", table),
            "agreement_md": atomic_write_text(Path(folder) / "agreement.md", markdown(table))}
