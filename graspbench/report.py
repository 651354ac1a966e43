"""Table I from per-sample evaluation records: aggregation with bootstrap CIs, md/csv/json.

The evaluation runner (`graspbench.benchmark`) writes one record (a JSON-able dict) per evaluated
depth image; this module only reads them, so a table can be rebuilt from saved records at any time
without re-simulating. Record keys used here: object, sample_index, status ("ok"/"failed"), reason,
valid, avpp_needed, avpp_distance (m), the headline protocol's force_closure (nominal), quality,
robustness and robustness_valid (FC rate over the displaced copies, colliding copies counted as
failures / left out), epsilon, and "protocols": {name: {force_closure, quality, robustness,
robustness_valid}} for every quality protocol scored. The example-grasp pictures are in
`graspbench.example_grasps`.

Columns follow Schmidt et al. (ICRA 2018), Table I: "Grasp is valid" = share of samples whose open
hand, after AVPP, is not in collision with the full object model; "Average Force Closure" = mean over
all samples of the force-closure rate over the displaced copies (invalid and failed samples count 0),
under both denominators (the paper does not say which it uses); "Quality" = Simox quality of the
nominal grasp (0 when invalid or not force closure); "AVPP necessary" = share of samples AVPP moved.
Beyond the paper: nominal force closure, classical Ferrari–Canny epsilon, mean AVPP distance, the
number of failed samples, and every other protocol's columns (`PROTOCOL_METRICS`).
"""

from __future__ import annotations

import csv
import io
import math
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# ---------------------------------------------------------------------- the paper's Table I
# Schmidt et al. 2018, Table I, as fractions (the paper prints percentages and "0,12"-style decimals).
PAPER_TABLE1: dict[str, dict[str, float]] = {
    name: {"valid": v / 100, "force_closure": fc / 100, "quality": q, "avpp": a / 100}
    for name, v, fc, q, a in [
        ("bottle3", 82, 40, 0.12, 42),
        ("salt", 94, 63, 0.29, 57),
        ("oil", 91, 74, 0.19, 40),
        ("hammer10", 91, 37, 0.11, 75),
        ("cup", 100, 78, 0.32, 51),
        ("appletea", 81, 50, 0.20, 59),
        ("apple", 100, 90, 0.35, 6),
        ("cheerios", 66, 12, 0.04, 89),
        ("bottle4", 96, 80, 0.36, 32),
        ("bottle5", 93, 82, 0.32, 22),
        ("banana", 96, 43, 0.15, 53),
        ("bleach", 96, 84, 0.32, 18),
        ("hammer11", 93, 46, 0.10, 68),
        ("spraybottle", 88, 58, 0.13, 48),
        ("softcake", 66, 22, 0.11, 85),
        ("hammer8", 89, 27, 0.06, 83),
        ("softball", 95, 74, 0.27, 37),
        ("spam12_oz", 81, 63, 0.18, 54),
        ("hammer7", 89, 26, 0.06, 78),
    ]
}
PAPER_KEYS = ("valid", "force_closure", "quality", "avpp")


def _paper_mean(names) -> dict[str, float]:
    rows = [PAPER_TABLE1[n] for n in names if n in PAPER_TABLE1]
    if not rows:
        return {}
    return {k: float(np.mean([r[k] for r in rows])) for k in PAPER_KEYS}


PAPER_MEAN: dict[str, float] = _paper_mean(PAPER_TABLE1)


# ---------------------------------------------------------------------- columns
@dataclass(frozen=True)
class Column:
    """One Table I column: `key` in the aggregated table, `header` in the Markdown, `kind` says how to
    print it ("rate" as %, "score" with 2 decimals, "epsilon" with 3, "mm", "count"), `paper` whether
    the paper has it, `source` the record key averaged (None for derived columns)."""

    key: str
    header: str
    kind: str
    paper: bool
    source: str | None
    description: str


COLUMNS: tuple[Column, ...] = (
    Column("valid", "Grasp is valid", "rate", True, "valid",
           "share of samples whose open hand, after AVPP, is not in collision with the full object model"),
    Column("force_closure", "Average Force Closure", "rate", True, "robustness",
           "mean over all samples of the force-closure rate over the displaced copies, copies that start in "
           "collision counted as failures (Simox's forceClosureRateCol; invalid = 0)"),
    Column("quality", "Quality", "score", True, "quality",
           "mean Simox quality of the nominal grasp (0 when invalid or not force closure)"),
    Column("avpp", "AVPP necessary", "rate", True, "avpp_needed",
           "share of samples whose initial pose collided with the mapped depth pixels, so AVPP moved the hand"),
    Column("force_closure_valid", "Average Force Closure, colliding copies left out", "rate", False,
           "robustness_valid",
           "as Average Force Closure, but each sample's rate is over its displaced copies that do not start in "
           "collision (Simox's forceClosureRate; 0 when all collide; invalid = 0)"),
    Column("nominal_force_closure", "Nominal FC", "rate", False, "force_closure",
           "share of samples whose nominal (undisplaced) grasp has force closure (invalid = 0)"),
    Column("epsilon", "Classical ε", "epsilon", False, "epsilon",
           "mean classical Ferrari–Canny epsilon of the nominal grasp (0 when invalid or not force closure)"),
    Column("hold", "Holds", "rate", False, "held",
           "share of samples whose nominal grasp holds in MuJoCo's dynamic hold test (graspbench.physics.hold: "
           "loads of k·m·g along ±x, ±y, ±z; invalid, untested or diverged = 0; docs/physics.md)"),
    Column("avpp_distance_mm", "AVPP distance", "mm", False, None,
           "mean distance AVPP moved the hand back, over the samples where it was needed"),
    Column("failures", "Failures", "count", False, None,
           "samples where the method raised or returned a non-finite or non-rotation pose (scored as invalid)"),
)
# The columns with a per-sample value, a mean and a bootstrap CI, in order.
METRICS: tuple[str, ...] = tuple(c.key for c in COLUMNS if c.source is not None)
_SOURCE = {c.key: c.source for c in COLUMNS if c.source is not None}
# Scores that are 0 by definition when the grasp is invalid or the sample failed.
_ZERO_WHEN_INVALID = ("force_closure", "force_closure_valid", "quality", "nominal_force_closure", "epsilon",
                      "hold")
# Per quality protocol: (metric key, header, kind, the record's per-protocol field). A record's
# "protocols" holds {name: {field: value}}; the aggregated table holds row["protocols"][name][key].
PROTOCOL_METRICS: tuple[tuple[str, str, str, str], ...] = (
    ("force_closure", "Average Force Closure, colliding copies = failures", "rate", "robustness"),
    ("force_closure_valid", "Average Force Closure, colliding copies left out", "rate", "robustness_valid"),
    ("nominal_force_closure", "Nominal FC", "rate", "force_closure"),
    ("quality", "Quality", "score", "quality"),
)
PAPER_UNDEFINED = "definition not given in the paper"
PAPER_HAND = "armar3_right"  # the hand of the paper's Table I
# Tasks whose objects and protocol are the paper's: with PAPER_HAND, their runs stand beside Table I.
PAPER_TASKS = ("table1", "table1-quick")
FC_FOOTNOTE = ("† The paper reports one Average Force Closure per object and does not say whether displaced copies "
               "that start in collision count as failures or are left out (" + PAPER_UNDEFINED + "); its value is "
               "shown beside both denominators.")


def _finite(x: Any) -> float:
    """A record value as float; missing, None or non-finite → 0 (a broken score never counts as good)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return 0.0
    return v if math.isfinite(v) else 0.0


class RecordFormatError(ValueError):
    """Records written by an older evaluation (before format 2, without per-protocol scores)."""


def record_protocols(records: list[dict]) -> tuple[str, ...]:
    """The protocol names of a run's records: the first record's headline ("protocol"), then the rest
    of its "protocols" (the presets in their usual order, then by name: stored JSON keeps no order);
    a `RecordFormatError` naming the object and sample when a record has none."""
    for r in records:
        if not isinstance(r.get("protocols"), dict):
            raise RecordFormatError(
                f"record {r.get('object')} #{r.get('sample_index')}: no per-protocol scores (\"protocols\"); it was "
                "written by an evaluation before format 2 — re-run the evaluation (`python -m graspbench run`), "
                "which recomputes such chunks")
    if not records:
        return ()
    names = list(records[0]["protocols"])
    head = records[0].get("protocol") if records[0].get("protocol") in names else None
    order = ("simox", "classical", "soft")
    rest = sorted((n for n in names if n != head), key=lambda n: (order.index(n) if n in order else len(order), n))
    return tuple(([head] if head else []) + rest)


def metric_keys(protocols=()) -> list[str]:
    """The aggregated metrics: `METRICS`, then `<protocol>:<metric>` for every protocol and PROTOCOL_METRICS."""
    return list(METRICS) + [f"{p}:{m[0]}" for p in protocols for m in PROTOCOL_METRICS]


def sample_values(record: dict, protocols=()) -> dict[str, float]:
    """The per-sample value of every metric (`metric_keys(protocols)`). Failed samples are invalid with
    all scores 0, and an invalid grasp scores 0 whatever the runner wrote, as in the paper."""
    ok = record.get("status", "ok") == "ok"
    vals = {k: _finite(record.get(src, 0.0)) for k, src in _SOURCE.items()}
    valid = ok and bool(record.get("valid", False))
    vals["valid"] = float(valid)
    vals["avpp"] = float(ok and bool(record.get("avpp_needed", False)))
    per = record.get("protocols") or {}
    for p in protocols:
        if p not in per:
            raise RecordFormatError(f"record {record.get('object')} #{record.get('sample_index')}: no scores for "
                                    f"protocol {p!r} (it has: {', '.join(per) or 'none'})")
        for key, _h, _k, src in PROTOCOL_METRICS:
            vals[f"{p}:{key}"] = _finite(per[p].get(src, 0.0))
    if not valid:
        for k in list(vals):
            if k in _ZERO_WHEN_INVALID or ":" in k:
                vals[k] = 0.0
    for k in ["nominal_force_closure"] + [f"{p}:nominal_force_closure" for p in protocols]:
        vals[k] = float(vals[k] > 0)
    for k in ["force_closure", "force_closure_valid"] + [f"{p}:{m}" for p in protocols
                                                         for m in ("force_closure", "force_closure_valid")]:
        vals[k] = min(max(vals[k], 0.0), 1.0)
    return vals


# ---------------------------------------------------------------------- aggregation
def _object_rng(seed: int, name: str) -> np.random.Generator:
    """A generator per (seed, object): an object's CI does not depend on which other objects are in the
    table or in what order."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode("utf-8"))])


def aggregate(records: list[dict], *, seed: int = 0, n_boot: int = 1000, objects: list[str] | None = None,
              protocols: tuple[str, ...] | list[str] | None = None) -> dict:
    """Per-object Table I rows with 95% percentile bootstrap CIs, a mean row and the paper's values.

    Each object's samples are resampled with replacement `n_boot` times; the mean row's CI uses, per
    replicate, the mean over objects of the per-object replicate means (so objects weigh equally, as in
    a mean over Table I rows). With `objects`, rows come in that order (an object without records gets an
    empty row) and records of other objects are left out. `protocols`: the quality protocols to tabulate
    (default: the records' own, `record_protocols`; the first is the headline, whose scores are the flat
    columns); each row's "protocols" holds `{name: {metric, metric_ci}}` for PROTOCOL_METRICS, with the
    same bootstrap resamples as the flat columns. Records without per-protocol scores (older runs) raise
    `RecordFormatError`. Deterministic for the same records, seed and n_boot."""
    if int(n_boot) < 1:
        raise ValueError(f"aggregate: n_boot must be >= 1, got {n_boot}")
    protocols = tuple(record_protocols(records) if protocols is None else protocols)
    if records:
        record_protocols(records)
    keys = metric_keys(protocols)
    groups: dict[str, list[dict]] = {}
    for name in objects or []:
        groups[name] = []
    for r in records:
        name = str(r["object"])
        if objects is not None and name not in groups:
            continue
        groups.setdefault(name, []).append(r)
    rows, boots = [], []
    for name, recs in groups.items():
        recs = sorted(recs, key=lambda r: int(r.get("sample_index", 0)))
        row: dict[str, Any] = {"object": name, "samples": len(recs),
                               "failures": sum(r.get("status", "ok") != "ok" for r in recs)}
        if recs:
            X = np.array([[v[k] for k in keys] for v in (sample_values(r, protocols) for r in recs)], dtype=np.float64)
            idx = _object_rng(seed, name).integers(0, len(recs), size=(int(n_boot), len(recs)))
            B = X[idx].mean(axis=1)  # (n_boot, metrics)
            boots.append(B)
            means = X.mean(axis=0)
            lo, hi = np.percentile(B, [2.5, 97.5], axis=0)
            for j, k in enumerate(keys):
                row[k] = float(means[j])
                row[f"{k}_ci"] = [float(lo[j]), float(hi[j])]
            d = [1000.0 * _finite(r.get("avpp_distance", 0.0)) for r in recs
                 if r.get("status", "ok") == "ok" and r.get("avpp_needed")]
            row["avpp_distance_mm"] = float(np.mean(d)) if d else None
        else:
            for k in keys:
                row[k] = None
                row[f"{k}_ci"] = [None, None]
            row["avpp_distance_mm"] = None
        rows.append(row)
    mean: dict[str, Any] = {"object": "mean", "samples": sum(r["samples"] for r in rows),
                            "failures": sum(r["failures"] for r in rows)}
    filled = [r for r in rows if r["samples"]]
    if filled:
        M = np.mean(np.stack(boots), axis=0)  # (n_boot, metrics): mean over objects per replicate
        lo, hi = np.percentile(M, [2.5, 97.5], axis=0)
        for j, k in enumerate(keys):
            mean[k] = float(np.mean([r[k] for r in filled]))
            mean[f"{k}_ci"] = [float(lo[j]), float(hi[j])]
    else:
        for k in keys:
            mean[k] = None
            mean[f"{k}_ci"] = [None, None]
    d = [r["avpp_distance_mm"] for r in filled if r["avpp_distance_mm"] is not None]
    mean["avpp_distance_mm"] = float(np.mean(d)) if d else None
    for row in rows + [mean]:  # "<protocol>:<metric>" → row["protocols"][protocol][metric]
        row["protocols"] = {p: {} for p in protocols}
        for k in [k for k in keys if ":" in k]:
            p, m = k.split(":", 1)
            row["protocols"][p][m] = row.pop(k)
            row["protocols"][p][f"{m}_ci"] = row.pop(f"{k}_ci")
    names = [r["object"] for r in rows]
    paper = {"objects": {n: dict(PAPER_TABLE1[n]) for n in names if n in PAPER_TABLE1},
             "mean": _paper_mean(names), "mean_all": dict(PAPER_MEAN)}
    paper["agreement"] = paper_agreement(rows, protocols)
    return {"objects": rows, "mean": mean, "paper": paper, "metrics": list(METRICS), "protocols": list(protocols),
            "protocol_metrics": [m[0] for m in PROTOCOL_METRICS],
            "bootstrap": {"n_boot": int(n_boot), "seed": int(seed), "level": 0.95, "kind": "percentile"}}


AGREEMENT_METRICS = (("force_closure", "force_closure", "Average Force Closure, colliding copies = failures"),
                     ("force_closure_valid", "force_closure", "Average Force Closure, colliding copies left out"),
                     ("quality", "quality", "Quality"), ("valid", "valid", "Grasp is valid"))


def paper_agreement(rows: list[dict], protocols) -> dict[str, Any]:
    """How well our per-object values follow the paper's: Pearson r over the objects both have, per
    metric, under the simox protocol (the paper's; None when the run did not score it or fewer than 3
    objects are the paper's). The same r for a baseline as for a learned method says the objects, not the
    method, drive the agreement. rows: aggregated per-object rows (with "protocols")."""
    out: dict[str, Any] = {"protocol": "simox", "objects": 0}
    pairs = [(r, PAPER_TABLE1[r["object"]]) for r in rows if r["object"] in PAPER_TABLE1]
    out["objects"] = len(pairs)
    for key, pk, _label in AGREEMENT_METRICS:
        out[key] = None
        if "simox" not in protocols or len(pairs) < 3:
            continue
        ours = [(r.get("protocols", {}).get("simox", {}) | {"valid": r.get("valid")}).get(key) for r, _ in pairs]
        if any(v is None or not math.isfinite(float(v)) for v in ours):
            continue
        a, b = np.asarray(ours, dtype=np.float64), np.asarray([p[pk] for _, p in pairs], dtype=np.float64)
        if a.std() > 0 and b.std() > 0:
            out[key] = float(np.corrcoef(a, b)[0, 1])
    return out


def _agreement_md(table: dict) -> list[str]:
    ag = (table.get("paper") or {}).get("agreement")
    if not ag or not any(ag.get(k) is not None for k, _pk, _l in AGREEMENT_METRICS):
        return []
    cells = [f"{label}: r = {ag[k]:.2f}" if ag.get(k) is not None else f"{label}: –" for k, _pk, label in AGREEMENT_METRICS]
    return [f"Per-object agreement with the paper (Pearson r over the {ag['objects']} objects of Table I, protocol "
            f"`simox`): " + "; ".join(cells) + ". Where a baseline (oracle, centroid, random) agrees about as well "
            "as a learned method, a matching mean says more about the objects than about the method: compare the "
            "`r vs paper` column of the leaderboard.", ""]


def table_protocols(table: dict, meta: dict | None = None) -> list[str]:
    """The protocols of an aggregated table, headline first; a table from before format 2 (no
    "protocols") has one, its meta's "protocol" (default "simox"), with only the flat columns."""
    if isinstance(table.get("protocols"), list):
        return list(table["protocols"])
    return [str((meta or {}).get("protocol") or "simox")]


def protocol_value(row: dict, protocol: str, metric: str, table: dict, meta: dict | None = None):
    """(value, ci) of `metric` (a PROTOCOL_METRICS key) of `protocol` in a table row; a legacy table's one
    protocol reads the flat columns (its quality and left-out denominator may be absent: None)."""
    per = row.get("protocols")
    if isinstance(per, dict) and protocol in per:
        return per[protocol].get(metric), per[protocol].get(f"{metric}_ci")
    if not isinstance(table.get("protocols"), list) and protocol == table_protocols(table, meta)[0]:
        return row.get(metric), row.get(f"{metric}_ci")
    return None, None


# ---------------------------------------------------------------------- formatting
def _fmt(kind: str, v: Any) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if kind == "rate":
        return f"{100 * v:.0f}%"
    if kind == "score":
        return f"{v:.2f}"
    if kind == "epsilon":
        return f"{v:.3f}"
    if kind == "mm":
        return f"{v:.1f} mm"
    return str(int(v))


def _fmt_ci(kind: str, v: Any, ci) -> str:
    if v is None or ci is None or ci[0] is None:
        return "–"
    if kind == "rate":
        return f"{100 * v:.0f}% [{100 * ci[0]:.0f}–{100 * ci[1]:.0f}%]"
    f = {"score": "{:.2f}", "epsilon": "{:.3f}"}.get(kind, "{:.3g}")
    return f"{f.format(v)} [{f.format(ci[0])}–{f.format(ci[1])}]"


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def protocol_label(name: str, meta: dict | None = None) -> str:
    """A protocol's name with what it is, from its recorded values (meta["protocols"]) or the preset."""
    d = protocol_dicts(meta or {}).get(name)
    if d is None:
        return name
    if d.get("measure") == "simox":
        return f"{name} (Simox quality, 45° cone: the paper's)"
    contact = "soft-finger" if d.get("contact_model") == "soft" else "hard-finger"
    return f"{name} ({contact} Ferrari–Canny ε, μ = {d.get('mu')})"


def protocol_dicts(meta: dict) -> dict[str, dict]:
    """`{name: QualityProtocol.to_dict()}` as recorded in a run's meta (empty for older runs)."""
    out = {}
    for d in meta.get("protocols") or []:
        if isinstance(d, dict) and "name" in d:
            out[str(d["name"])] = d
    return out


def _is_simox(name: str, meta: dict) -> bool:
    d = protocol_dicts(meta).get(name)
    return (d.get("measure") == "simox") if d is not None else name == "simox"


def _protocol_values_md(meta: dict, names: list[str]) -> list[str]:
    """The recorded values of every protocol, one column each (QualityProtocol.to_dict())."""
    dicts = protocol_dicts(meta)
    if not dicts:
        return [f"Protocol values not recorded in this run (older format); protocol: {meta.get('protocol', '?')}."]
    cols = [n for n in names if n in dicts] + [n for n in dicts if n not in names]
    fields = sorted({k for n in cols for k in dicts[n]})  # sorted: the same table whichever way meta was read
    rows = [[f] + [f"`{dicts[n].get(f, '–')}`" for n in cols] for f in fields if f != "name"]
    return [_md_table(["field"] + cols, rows)]


def is_beside_paper(meta: dict) -> bool:
    """Whether a run's table is set beside the paper's numbers: ARMAR-III on one of the paper's tasks."""
    return meta.get("hand", PAPER_HAND) == PAPER_HAND and str(meta.get("task", PAPER_TASKS[0])) in PAPER_TASKS


def shown_title(title: str, meta: dict) -> str:
    """`title` as the table files show it: a run that is not beside the paper (another hand or task)
    is not headed "Table I" (its results would mislead beside the paper's), in table1.md and table1.json alike."""
    if not is_beside_paper(meta) and title.startswith("Table I"):
        return "Results" + title[len("Table I"):]
    return title


def markdown(table: dict, *, title: str, meta: dict) -> str:
    """Table I as Markdown: the protocols side by side (means), the headline protocol's per-object table
    beside the paper, one per-object table per other protocol, the CIs, the protocols' values and the
    provenance."""
    cols = {c.key: c for c in COLUMNS}
    paper = table.get("paper", {})
    # The paper's numbers are the ARMAR-III hand's on the paper's tasks: beside another hand's or task's
    # results they would mislead (and such a table is not headed "Table I").
    beside_paper = is_beside_paper(meta)
    title = shown_title(title, meta)
    if not beside_paper:
        paper = {}
    p_obj, p_mean = paper.get("objects", {}), paper.get("mean", {})
    n_pert = meta.get("perturbations", "N")
    names = table_protocols(table, meta)
    head = names[0]
    head_simox = _is_simox(head, meta)
    show_eps = "classical" not in names
    fc_mark = " †" if head_simox and beside_paper else ""
    header = (["Object", cols["valid"].header, "Average Force Closure, colliding copies = failures" + fc_mark,
               "…, colliding copies left out" + fc_mark, cols["quality"].header, cols["avpp"].header, "Nominal FC",
               cols["hold"].header]
              + (["Classical ε"] if show_eps else []) + ["AVPP distance", "Failures"])
    with_paper = ({"valid", "avpp"} | ({"force_closure", "quality"} if head_simox else set())) if beside_paper else set()
    hold_run = bool((meta.get("hold") or {}).get("enabled", False))  # runs without the hold test: "–"

    def main_row(row: dict, p: dict, bold: bool) -> list[str]:
        name = f"**{row['object']}**" if bold else row["object"]
        cells = [name]
        for k, pk in (("valid", "valid"), ("force_closure", "force_closure"), ("force_closure_valid", "force_closure"),
                      ("quality", "quality"), ("avpp", "avpp")):
            kind = "epsilon" if k == "quality" and not head_simox else cols[k].kind
            ours = _fmt(kind, row.get(k))
            if pk in with_paper:
                cells.append(f"{ours} ({_fmt(kind, p[pk])})" if pk in p else f"{ours} (–)")
            else:
                cells.append(ours)
        cells += [_fmt("rate", row.get("nominal_force_closure")), _fmt("rate", row.get("hold")) if hold_run else "–"] + (
            [_fmt("epsilon", row.get("epsilon"))] if show_eps else []) + [
            _fmt("mm", row.get("avpp_distance_mm")), str(int(row.get("failures", 0)))]
        return [f"**{c}**" if bold and i else c for i, c in enumerate(cells)]

    rows = [main_row(r, p_obj.get(r["object"], {}), False) for r in table["objects"]]
    rows.append(main_row(table["mean"], p_mean, True))

    # the protocols side by side: means over objects, with CIs
    m = table["mean"]
    side_header = ["Protocol", "Average Force Closure, colliding copies = failures",
                   "Average Force Closure, colliding copies left out", "Nominal FC", "Quality"]
    side_rows = []
    if p_mean:
        fcp = _fmt("rate", p_mean.get("force_closure")) + " †"
        side_rows.append(["paper (Schmidt et al. 2018, Simox)", fcp, fcp, "–", _fmt("score", p_mean.get("quality"))])
    for n in names:
        cells = [protocol_label(n, meta) + (" — headline" if n == head else "")]
        for key, _h, kind, _src in PROTOCOL_METRICS:
            v, ci = protocol_value(m, n, key, table, meta)
            cells.append(_fmt_ci("epsilon" if kind == "score" and not _is_simox(n, meta) else kind, v, ci)
                         if v is not None else "not recorded")
        side_rows.append(cells)

    ci_keys = list(METRICS)
    ci_header = ["Object", "samples"] + [cols[k].header for k in ci_keys]
    ci_rows = [[r["object"], str(r["samples"])]
               + [_fmt_ci(cols[k].kind, r.get(k), r.get(f"{k}_ci")) for k in ci_keys] for r in table["objects"]]
    ci_rows.append(["**mean**", str(m["samples"])]
                   + [_fmt_ci(cols[k].kind, m.get(k), m.get(f"{k}_ci")) for k in ci_keys])
    boot = table.get("bootstrap", {})
    parts = [
        f"# {title}",
        "",
        f"Quality protocols, scored on the same executed grasps and the same displaced copies (one closing per "
        f"pose): {', '.join(protocol_label(n, meta) for n in names)}. The first, `{head}`, is the headline: the "
        "per-object columns below and the leaderboard's order are its; every protocol's values are listed under "
        "“Quality protocols” at the end.",
        "",
        "Columns as in Table I of Schmidt et al. (ICRA 2018). **Grasp is valid**: the open hand, after AVPP, "
        "is not in collision with the full object model. **Average Force Closure**: per sample, the share of "
        f"{n_pert} slightly displaced copies of the grasp that have force closure, averaged over all samples; "
        "invalid (and failed) samples count 0. Two denominators: copies that start in collision counted as "
        "failures (Simox's `forceClosureRateCol`) or left out (Simox's `forceClosureRate`). **Quality**: the "
        "protocol's quality of the nominal grasp (Simox's for simox, the Ferrari–Canny ε for the others), 0 "
        "when it is invalid or not force closure. **AVPP necessary**: share of samples whose initial pose "
        "collided with the mapped depth pixels, so AVPP moved the hand back. Beyond the paper: **Nominal FC** "
        "(share of nominal grasps with force closure), "
        + ("**Classical ε** (Ferrari–Canny epsilon of the nominal grasp, 0 when invalid or not FC), " if show_eps else "")
        + "**AVPP distance** (mean distance AVPP moved the hand, where it did) and **Failures** (samples where "
        "the method raised or returned no usable pose; scored as invalid).",
        "",
        ("Each `ours (paper)` cell puts the paper's value beside ours. The paper's values are on the paper's "
         "objects; ours are on graspbench's stand-in objects of the same names (YCB meshes or procedural "
         "stand-ins, see docs/objects.md), so the two sit side by side for orientation, not as an exact match. "
         "The paper's force closure and quality are Simox's, so they stand only beside the simox protocol. The "
         "mean row's paper value is the mean of the paper's rows for the objects in this table." if beside_paper
         else "The paper's values are not shown: they are the ARMAR-III hand's on the paper's tasks."),
        "",
        "## Protocols side by side (means over objects, 95% CI)",
        "",
        _md_table(side_header, side_rows),
        "",
        *([FC_FOOTNOTE, ""] if beside_paper else []),
        *(_agreement_md(table) if beside_paper else [
            f"The paper's values (ARMAR-III on {', '.join(PAPER_TASKS)}) are not shown: this run's "
            + (f"hand is `{meta.get('hand')}`." if meta.get('hand', PAPER_HAND) != PAPER_HAND else f"task is `{meta.get('task')}`."), ""]),
        f"## Table I — protocol `{head}`" if beside_paper else f"## Per-object results — protocol `{head}`",
        "",
        _md_table(header, rows),
        "",
    ]
    if head_simox and beside_paper:
        parts += [FC_FOOTNOTE, ""]
    for n in names[1:]:
        simox = _is_simox(n, meta)
        mark = " †" if simox and beside_paper else ""
        ph = ["Object"] + [h + (mark if k.startswith("force_closure") else "") for k, h, _kind, _s in PROTOCOL_METRICS]
        prow = []
        for r, pr in [(r, p_obj.get(r["object"], {})) for r in table["objects"]] + [(m, p_mean)]:
            bold = r is m
            cells = [f"**{r['object']}**" if bold else r["object"]]
            for key, _h, kind, _src in PROTOCOL_METRICS:
                v, ci = protocol_value(r, n, key, table, meta)
                kind = "epsilon" if kind == "score" and not simox else kind
                c = _fmt_ci(kind, v, ci) if v is not None else "not recorded"
                pk = "force_closure" if key.startswith("force_closure") else key
                if simox and beside_paper and pk in ("force_closure", "quality"):
                    c += f" ({_fmt(kind, pr[pk])})" if pk in pr else " (–)"
                cells.append(f"**{c}**" if bold else c)
            prow.append(cells)
        parts += [f"## Protocol `{n}` — per object (95% CI)", "", protocol_label(n, meta) + ".", "",
                  _md_table(ph, prow), ""]
        if simox and beside_paper:
            parts += [FC_FOOTNOTE, ""]
    from graspbench.paired import markdown as paired_markdown

    parts += paired_markdown(table.get("paired"))
    parts += [
        f"## 95% confidence intervals (protocol `{head}`)",
        "",
        f"Percentile bootstrap over each object's samples ({boot.get('n_boot', '?')} resamples, seed "
        f"{boot.get('seed', '?')}); the mean row resamples within every object and averages over objects.",
        "",
        _md_table(ci_header, ci_rows),
        "",
        "## Quality protocols",
        "",
        "Every setting that changes a score (`graspbench.quality.QualityProtocol.to_dict()`), per protocol:",
        "",
        *_protocol_values_md(meta, names),
        "",
        "## Provenance",
        "",
    ]
    order = ["task", "task_hash", "method", "samples_per_object", "perturbations", "seed", "commit", "command",
             "seconds", "date"]
    keys = [k for k in order if k in meta] + sorted(k for k in meta if k not in order and k != "protocols")
    for k in keys:
        v = meta[k]
        if k == "seconds" and isinstance(v, (int, float)):
            v = f"{v:.1f}"
        v = "—" if v is None else v  # never Python's None
        parts.append(f"- {k}: `{v}`" if k in ("command", "commit", "task_hash") else f"- {k}: {v}")
    return "\n".join(parts) + "\n"


def csv_text(table: dict, meta: dict | None = None) -> str:
    """Table I as CSV: one row per object, then a "mean" row; raw fractions, empty cells where undefined.
    The flat columns are the headline protocol's; then `<protocol>:<metric>` (+ `_lo`, `_hi`) for every
    protocol. Plain CSV: the header is the first line (`csv.DictReader`, `pandas.read_csv` read it as it
    is); the protocols' values and what the columns mean live in the table1.json beside it (`meta`
    "protocols", and "csv": `csv_notes`)."""
    paper = table.get("paper", {})
    names = list(table.get("protocols") or []) if isinstance(table.get("protocols"), list) else []
    header = ["object", "samples", "failures"]
    for k in METRICS:
        header += [k, f"{k}_lo", f"{k}_hi"]
    for p in names:
        for key, *_ in PROTOCOL_METRICS:
            header += [f"{p}:{key}", f"{p}:{key}_lo", f"{p}:{key}_hi"]
    header += ["avpp_distance_mm"] + [f"paper_{k}" for k in PAPER_KEYS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)

    def num(v: Any) -> str:
        return "" if v is None else repr(float(v))

    for row, p in [(r, paper.get("objects", {}).get(r["object"], {})) for r in table["objects"]] + \
                  [(table["mean"], paper.get("mean", {}))]:
        cells = [row["object"], str(row["samples"]), str(row["failures"])]
        for k in METRICS:
            ci = row.get(f"{k}_ci") or [None, None]
            cells += [num(row.get(k)), num(ci[0]), num(ci[1])]
        for pn in names:
            per = (row.get("protocols") or {}).get(pn, {})
            for key, *_ in PROTOCOL_METRICS:
                ci = per.get(f"{key}_ci") or [None, None]
                cells += [num(per.get(key)), num(ci[0]), num(ci[1])]
        cells += [num(row.get("avpp_distance_mm"))] + [num(p.get(k)) for k in PAPER_KEYS]
        w.writerow(cells)
    return buf.getvalue()


def csv_notes(table: dict) -> dict[str, Any]:
    """What table1.csv's columns mean (kept in table1.json, "csv"; the CSV itself is plain)."""
    names = list(table.get("protocols") or []) if isinstance(table.get("protocols"), list) else []
    return {"headline_protocol": names[0] if names else None, "protocols": names,
            "columns": "the flat columns are the headline protocol's; then <protocol>:<metric> with _lo/_hi "
                       "(95% bootstrap interval); raw fractions, empty where undefined",
            "paper_columns": f"Simox's (force closure: {PAPER_UNDEFINED} as to the denominator)",
            "protocol_values": "meta.protocols (QualityProtocol.to_dict())"}


def read_csv_table(path: Path) -> list[dict[str, str]]:
    """The rows of a table1.csv written by `csv_text` ("#" lines of tables written before CSVs were plain
    are skipped)."""
    lines = [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]
    return list(csv.DictReader(lines))


def write_table(folder: Path, table: dict, *, title: str, meta: dict) -> dict[str, Path]:
    """Write table1.json (table + meta), table1.csv and table1.md into `folder` (each atomically)."""
    from graspbench.io import atomic_write_json, atomic_write_text

    folder = Path(folder)
    title = shown_title(title, meta)
    return {
        "json": atomic_write_json(folder / "table1.json", {"title": title, "meta": meta, "table": table,
                                                            "csv": csv_notes(table)}),
        "csv": atomic_write_text(folder / "table1.csv", csv_text(table, meta)),
        "md": atomic_write_text(folder / "table1.md", markdown(table, title=title, meta=meta)),
    }


def read_table(path: Path) -> dict:
    """A table1.json as written by `write_table`: {"title", "meta", "table"}."""
    import json

    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or not isinstance(doc.get("table"), dict) or "mean" not in doc["table"]:
        raise ValueError(f"{path}: not a table1.json (no table.mean)")
    return doc
