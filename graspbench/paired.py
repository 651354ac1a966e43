"""Paired comparison of two runs on the same views: a method against a baseline (`centroid`).

Every evaluation view is drawn from (seed, object, sample index) alone, whatever the method
(`graspbench.views`), so two runs of one task score different grasps on identical images and object
poses. The difference of their per-sample scores is then a paired measurement: much tighter than the
difference of two independent means.

Per measure (the headline protocol's flat columns, `graspbench.report.sample_values`):
    force_closure          Average Force Closure, colliding displaced copies counted as failures
    force_closure_valid    … colliding copies left out
    nominal_force_closure  force closure of the nominal (undisplaced) grasp
the difference per object is the mean over its matched samples of (method − baseline); the headline
difference is the mean over objects (objects weigh equally, as in Table I's mean row), with a 95 %
percentile bootstrap CI that resamples matched pairs within each object (`n_boot`, seeded per object
as `graspbench.report.aggregate`); `wins`/`ties`/`losses` count objects by the sign of their difference.
"""

from __future__ import annotations

import csv
import hashlib
from pathlib import Path
from typing import Any

import numpy as np

MEASURES: tuple[tuple[str, str], ...] = (
    ("force_closure", "Average Force Closure (colliding copies = failures)"),
    ("force_closure_valid", "Average Force Closure (colliding copies left out)"),
    ("nominal_force_closure", "Nominal force closure"),
)
BASELINE = "centroid"


def records_from_samples_csv(path: str | Path) -> list[dict[str, Any]]:
    """A run's `samples.csv` as records with the flat fields `report.sample_values` reads (object,
    sample_index, status, valid, avpp_needed, force_closure, robustness, robustness_valid, quality, …)."""
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            rec: dict[str, Any] = {"object": row["object"], "sample_index": int(row["sample_index"]),
                                   "status": row.get("status") or "ok"}
            for key in ("valid", "avpp_needed", "force_closure"):
                rec[key] = row.get(key) == "True"
            for key in ("robustness", "robustness_valid", "quality", "epsilon", "avpp_distance"):
                try:
                    rec[key] = float(row.get(key) or 0.0)
                except ValueError:
                    rec[key] = 0.0
            out.append(rec)
    return out


def _values(records) -> dict[tuple[str, int], np.ndarray]:
    from graspbench.report import sample_values

    out = {}
    for r in records:
        v = sample_values(r, ())
        out[(str(r["object"]), int(r.get("sample_index", 0)))] = np.array([v[k] for k, _ in MEASURES], np.float64)
    return out


def paired_difference(records, baseline_records, *, seed: int = 0, n_boot: int = 1000, baseline: str = BASELINE) -> dict[str, Any]:
    """Method − baseline on the samples both runs have (matched by object and sample index).

    Returns {"baseline", "pairs", "unmatched", "objects", "measures": {key: {"label", "difference",
    "ci": [lo, hi], "wins", "ties", "losses", "per_object": {object: difference}}}} (differences as
    fractions, e.g. 0.08 = +8 points); `pairs` 0 when the runs share no sample."""
    from graspbench.report import _object_rng

    a, b = _values(records), _values(baseline_records)
    keys = sorted(set(a) & set(b))
    by_obj: dict[str, list[np.ndarray]] = {}
    for k in keys:
        by_obj.setdefault(k[0], []).append(a[k] - b[k])
    out: dict[str, Any] = {"baseline": baseline, "pairs": len(keys), "unmatched": len(set(a) ^ set(b)),
                           "objects": len(by_obj), "n_boot": int(n_boot), "seed": int(seed), "measures": {}}
    if not by_obj:
        return out
    names = sorted(by_obj)
    diffs = {o: np.stack(by_obj[o]) for o in names}                  # (n_o, measures)
    per_obj = np.stack([diffs[o].mean(axis=0) for o in names])       # (objects, measures)
    boots = []
    for o in names:
        d = diffs[o]
        idx = _object_rng(seed, o).integers(0, len(d), size=(int(n_boot), len(d)))
        boots.append(d[idx].mean(axis=1))                            # (n_boot, measures)
    M = np.mean(np.stack(boots), axis=0)
    lo, hi = np.percentile(M, [2.5, 97.5], axis=0)
    for j, (key, label) in enumerate(MEASURES):
        col = per_obj[:, j]
        out["measures"][key] = {
            "label": label, "difference": float(col.mean()), "ci": [float(lo[j]), float(hi[j])],
            "wins": int((col > 1e-12).sum()), "ties": int((np.abs(col) <= 1e-12).sum()), "losses": int((col < -1e-12).sum()),
            "per_object": {o: float(v) for o, v in zip(names, col)}}
    return out


def against_baseline(records, results_folder: str | Path, method: str, *, seed: int = 0, n_boot: int = 1000,
                     baseline: str = BASELINE) -> dict[str, Any] | None:
    """The paired comparison of a run (its `records`, written to `results_folder/<method>/`) with the
    baseline run of the same task folder (`results_folder/<baseline>/samples.csv`), or None when the
    method is the baseline or no baseline run is there. Records the baseline file's SHA-256."""
    if method == baseline:
        return None
    path = Path(results_folder) / baseline / "samples.csv"
    if not path.is_file():
        return None
    out = paired_difference(records, records_from_samples_csv(path), seed=seed, n_boot=n_boot, baseline=baseline)
    out["baseline_samples_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def markdown(paired: dict[str, Any] | None) -> list[str]:
    """Lines of table1.md's "Against `centroid`" section (empty when there is nothing to compare)."""
    if not paired or not paired.get("measures"):
        return []
    b = paired["baseline"]
    lines = [f"## Paired against `{b}` (same views)", "",
             f"Difference of this run and the `{b}` run of the same task on the same {paired['pairs']} views "
             f"({paired['objects']} objects): mean over objects of the per-object mean difference, 95 % bootstrap CI "
             f"(matched pairs resampled within each object, {paired['n_boot']} replicates); objects won / tied / lost.", "",
             "| measure | difference (points) | 95% CI | objects won / tied / lost |", "|---|---:|---:|---:|"]
    for key, _label in MEASURES:
        m = paired["measures"][key]
        lines.append(f"| {m['label']} | {100 * m['difference']:+.1f} | [{100 * m['ci'][0]:+.1f}, {100 * m['ci'][1]:+.1f}] "
                     f"| {m['wins']} / {m['ties']} / {m['losses']} |")
    if paired.get("unmatched"):
        lines += ["", f"{paired['unmatched']} samples are in only one of the two runs and are left out."]
    return lines + [""]
