"""The leaderboard: one row per (task, hand, method) from the saved `results/<task>/<method>/table1.json`.

The hand of a row: `meta.hand` of its table1.json, else the hand of its task file (runs made before
the hand was recorded); a run with `--hand H` lives under results/<task>@H/ and names H.

Each row says how many objects the run evaluated ("objects") and whether it is its task as written
("as written": False for a run whose evaluation objects, samples or copies differ from the task file's;
marked ‡ in the Markdown). A table1.json from before these fields counts the objects of its per-object
rows and is taken as written (`run_scope`).

"hold rate": the mean over objects of the share of samples whose nominal grasp holds in the dynamic
hold test (`graspbench.physics.hold`; Table I's "Holds"), for runs made with the test (`meta.hold.enabled`);
"—" in the Markdown (empty in the CSV) for a run without it: an older table, or the test turned off.

Rebuilt from the tables alone (never from a run in memory), so it is the same whoever builds it and
whenever: no timestamps of its own, rows sorted by task, then Average Force Closure (best first).
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from pathlib import Path
from typing import Any

from graspbench.report import (FC_FOOTNOTE, PAPER_HAND, PAPER_MEAN, PAPER_TABLE1, PAPER_TASKS, protocol_value,
                               read_table, table_protocols)

PAPER_NAME = "paper (Schmidt et al. 2018)"
NOT_AS_WRITTEN = ("‡ not its task as written: the run's evaluation objects, samples or copies differ from the task "
                  "file's (a subset or a modified run, in its own results folder)")
HEADER = ["task", "hand", "method", "protocol", "objects", "samples/object", "perturbations", "valid",
          "avg force closure", "fc lo",
          "fc hi", "avg force closure (colliding left out)", "quality", "avpp", "nominal fc", "epsilon", "hold rate",
          "failures", "r vs paper (fc)", "protocols", "as written", "commit", "date"]
# Per protocol P (columns "P: <metric>"), after HEADER in the CSV; the Markdown's second table.
PROTOCOL_FIELDS = (("avg force closure", "force_closure"), ("avg force closure (colliding left out)",
                                                             "force_closure_valid"),
                   ("nominal fc", "nominal_force_closure"), ("quality", "quality"))
# The presets in this order first, then any other protocol a table names.
PROTOCOL_ORDER = ("simox", "classical", "soft")


def run_scope(doc: dict[str, Any]) -> dict[str, Any]:
    """What a run evaluated, from its table1.json `doc`: {"objects": [names], "n_objects": int,
    "as_written": bool}. Read from `meta` (else the top level); a table1.json from before these fields:
    the objects of its per-object rows that have samples, as written. A field of the wrong type raises
    a ValueError naming it."""
    meta = doc.get("meta") or {}

    def field(name: str) -> Any:
        return meta[name] if name in meta else doc.get(name)

    rows = (doc.get("table") or {}).get("objects") or []
    objects = field("objects")
    if objects is None:
        objects = [str(r["object"]) for r in rows if isinstance(r, dict) and r.get("samples")]
    elif not isinstance(objects, list) or not all(isinstance(o, str) for o in objects):
        raise ValueError(f"table1.json: \"objects\" must be a list of object names, got {objects!r:.80}")
    n = field("n_objects")
    if n is None:
        n = len(objects)
    elif not isinstance(n, int) or isinstance(n, bool) or n < 0:
        raise ValueError(f"table1.json: \"n_objects\" must be a whole number >= 0, got {n!r}")
    written = field("as_written")
    if written is None:
        written = True
    elif not isinstance(written, bool):
        raise ValueError(f"table1.json: \"as_written\" must be true or false, got {written!r}")
    return {"objects": list(objects), "n_objects": int(n), "as_written": written}


def hold_rate(doc: dict[str, Any]) -> float | None:
    """A table1.json `doc`'s hold rate (its mean row's "hold": the mean over objects), or None for a run
    without the hold test (no `meta.hold`, or not enabled: an older table, or the test off)."""
    meta = doc.get("meta") or {}
    hold = meta.get("hold") if isinstance(meta, dict) else None
    if not isinstance(hold, dict) or not hold.get("enabled"):
        return None
    v = ((doc.get("table") or {}).get("mean") or {}).get("hold")
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _row(path: Path, root: Path) -> dict[str, Any]:
    doc = read_table(path)
    scope = run_scope(doc)
    meta, t = doc.get("meta", {}) or {}, doc["table"]
    m = t["mean"]
    task_dir, method_dir = path.parent.parent.name, path.parent.name
    ci = m.get("force_closure_ci") or [None, None]
    names = table_protocols(t, meta)
    task = str(meta.get("task", task_dir))
    row = {
        "task": task, "hand": hand_of(task, meta), "method": str(meta.get("method_name") or meta.get("method", method_dir)),
        "objects": scope["n_objects"], "as written": scope["as_written"], "protocol": names[0],
        "samples/object": meta.get("samples_per_object"), "perturbations": meta.get("perturbations"),
        "valid": m.get("valid"), "avg force closure": m.get("force_closure"), "fc lo": ci[0], "fc hi": ci[1],
        "avg force closure (colliding left out)": m.get("force_closure_valid"),
        "quality": m.get("quality"), "avpp": m.get("avpp"), "nominal fc": m.get("nominal_force_closure"),
        "epsilon": m.get("epsilon"), "hold rate": hold_rate(doc), "failures": m.get("failures"),
        "r vs paper (fc)": (((t.get("paper") or {}).get("agreement") or {}).get("force_closure")
                            if hand_of(task, meta) == PAPER_HAND else None),  # the paper's numbers are ARMAR-III's
        "protocols": " ".join(names),
        "commit": meta.get("commit"), "date": meta.get("date"), "source": str(path.relative_to(root)),
        "by_protocol": {},
    }
    for p in names:
        row["by_protocol"][p] = {f: protocol_value(m, p, key, t, meta)[0] for f, key in PROTOCOL_FIELDS}
    return row


def hand_of(task_name: str, meta: dict[str, Any]) -> str:
    """The hand of a run: its recorded `hand`, else "NAME@HAND"'s HAND, else its task file's hand."""
    if meta.get("hand"):
        return str(meta["hand"])
    if "@" in task_name:
        return task_name.rpartition("@")[2]
    try:
        from graspbench.tasks import load_task

        return str(load_task(task_name).config["hand"])
    except Exception:  # noqa: BLE001 - a task file that is gone: say so, do not drop the row
        return "unknown"


def collect(results_root: Path) -> list[dict[str, Any]]:
    """Leaderboard rows (paper rows included), sorted; an unreadable table1.json is skipped with a warning."""
    rows = []
    for path in sorted(Path(results_root).glob("*/*/table1.json")):
        if path.parent.parent.name == "benchmarks":
            continue
        try:
            rows.append(_row(path, Path(results_root)))
        except Exception as exc:  # one broken file must not hide every other result
            warnings.warn(f"leaderboard: skipping {path}: {exc}")
    for task in sorted({r["task"] for r in rows} & set(PAPER_TASKS)):
        fc = PAPER_MEAN["force_closure"]  # one number; the paper does not say which denominator (both shown)
        rows.append({"task": task, "hand": "armar3_right", "method": PAPER_NAME, "objects": len(PAPER_TABLE1),
                     "as written": True, "protocol": "simox", "samples/object": 256,
                     "perturbations": 300, "valid": PAPER_MEAN["valid"], "avg force closure": fc,
                     "fc lo": None, "fc hi": None, "avg force closure (colliding left out)": fc,
                     "quality": PAPER_MEAN["quality"], "avpp": PAPER_MEAN["avpp"], "nominal fc": None,
                     "epsilon": None, "hold rate": None, "failures": None, "r vs paper (fc)": None, "protocols": "simox", "commit": None, "date": None,
                     "source": "graspbench.report.PAPER_MEAN",
                     "by_protocol": {"simox": {"avg force closure": fc, "avg force closure (colliding left out)": fc,
                                               "nominal fc": None, "quality": PAPER_MEAN["quality"]}}})

    def fc(r: dict) -> float:
        v = r["avg force closure"]
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else -1.0

    return sorted(rows, key=lambda r: (r["task"], r["hand"], -fc(r), r["method"]))


def _pct(v: Any) -> str:
    return "–" if v is None else f"{100 * float(v):.1f}%"


def _num(v: Any, fmt: str) -> str:
    return "–" if v is None else format(float(v), fmt)


def protocol_columns(rows: list[dict[str, Any]]) -> list[str]:
    """Every protocol some row has, presets first in PROTOCOL_ORDER."""
    names = list(dict.fromkeys(p for r in rows for p in r.get("by_protocol", {})))
    return [p for p in PROTOCOL_ORDER if p in names] + [p for p in names if p not in PROTOCOL_ORDER]


def markdown(rows: list[dict[str, Any]]) -> str:
    header = ["task", "hand", "method", "protocol", "objects", "samples/object", "perturbations", "valid",
              "avg force closure (95% CI)",
              "avg FC, colliding copies left out", "quality", "AVPP necessary", "nominal FC", "classical ε", "holds",
              "failures", "r vs paper", "commit", "date"]
    lines = ["# Leaderboard", "",
             "Built from the `results/<task>/<method>/table1.json` files by `python -m graspbench leaderboard`; "
             "means over objects (see each table1.md); the paper row is the mean of the paper's Table I. The first "
             "table is each run's headline protocol (column `protocol`); the second sets every protocol a run "
             "scored side by side, on the same executed grasps. Average Force Closure has two denominators: "
             "displaced copies that start in collision counted as failures, or left out. `r vs paper`: Pearson r of the "
             "run's per-object force closure (simox, colliding copies = failures) with the paper's Table I. "
             "`holds`: the hold rate, the mean over objects of the share of samples whose nominal grasp holds in "
             "MuJoCo's dynamic hold test (docs/physics.md; — : a run without the test). "
             "‡: not the task file as written (a subset of its objects, other samples or copies: "
             "results/<task>~<hash>/).", "",
             "| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 4 + ["---:"] * (len(header) - 4)) + "|"]
    paper_mark = lambda r: " †" if r["method"] == PAPER_NAME else ""  # noqa: E731
    for r in rows:
        fc = _pct(r["avg force closure"]) + paper_mark(r)
        if r["fc lo"] is not None and r["fc hi"] is not None:
            fc += f" [{100 * r['fc lo']:.1f}–{100 * r['fc hi']:.1f}%]"
        fcv = r.get("avg force closure (colliding left out)")
        cells = [r["task"] + ("" if r.get("as written", True) else " ‡"), r["hand"], r["method"], r.get("protocol") or "–",
                 "–" if r.get("objects") is None else str(r["objects"]),
                 "–" if r["samples/object"] is None else str(r["samples/object"]),
                 "–" if r["perturbations"] is None else str(r["perturbations"]), _pct(r["valid"]), fc,
                 ("not recorded" if fcv is None else _pct(fcv) + paper_mark(r)),
                 _num(r["quality"], ".3f"), _pct(r["avpp"]), _pct(r["nominal fc"]), _num(r["epsilon"], ".4f"),
                 "—" if r.get("hold rate") is None else _pct(r["hold rate"]),
                 "–" if r["failures"] is None else str(r["failures"]),
                 _num(r.get("r vs paper (fc)"), ".2f"),
                 "–" if not r["commit"] else f"`{str(r['commit'])[:10]}`", "–" if not r["date"] else str(r["date"])]
        lines.append("| " + " | ".join(cells) + " |")
    names = protocol_columns(rows)
    lines += ["", FC_FOOTNOTE, ""] + ([NOT_AS_WRITTEN, ""] if any(not r.get("as written", True) for r in rows) else [])
    lines += ["## Protocols side by side", "",
              "Per protocol: average force closure with colliding copies counted as failures / left out, and the "
              "protocol's quality (Simox's for simox, the Ferrari–Canny ε for classical and soft). "
              "“not recorded”: the run did not score that protocol (nothing here is estimated).", ""]
    head2 = ["task", "hand", "method"] + [f"{p}: avg FC (failures / left out)" for p in names] + [f"{p}: quality" for p in names]
    lines += ["| " + " | ".join(head2) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * (len(head2) - 3)) + "|"]
    for r in rows:
        bp = r.get("by_protocol", {})
        fcs, qs = [], []
        for p in names:
            if p not in bp:
                fcs.append("not recorded")
                qs.append("not recorded")
                continue
            v = bp[p]
            a, b = v["avg force closure"], v["avg force closure (colliding left out)"]
            fcs.append(f"{_pct(a)}{paper_mark(r)} / {'not recorded' if b is None else _pct(b) + paper_mark(r)}")
            qs.append(_num(v["quality"], ".3f" if p == "simox" else ".4f"))
        task = r["task"] + ("" if r.get("as written", True) else " ‡")
        lines.append("| " + " | ".join([task, r["hand"], r["method"]] + fcs + qs) + " |")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict[str, Any]]) -> str:
    names = protocol_columns(rows)
    extra = [f"{p}: {f}" for p in names for f, _ in PROTOCOL_FIELDS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(HEADER + extra + ["source"])
    for r in rows:
        per = [r.get("by_protocol", {}).get(p, {}).get(f) for p in names for f, _ in PROTOCOL_FIELDS]
        w.writerow(["" if r.get(k) is None else r[k] for k in HEADER]
                   + ["" if v is None else v for v in per] + [r["source"]])
    return buf.getvalue()


def rebuild(results_root: Path | None = None) -> tuple[Path, Path]:
    """Write `results/leaderboard.md` and `results/leaderboard.csv` from every table1.json; return both paths."""
    from graspbench.io import atomic_write_text
    from graspbench.paths import results_dir

    root = Path(results_root) if results_root is not None else results_dir()
    rows = collect(root)
    return (atomic_write_text(root / "leaderboard.md", markdown(rows)),
            atomic_write_text(root / "leaderboard.csv", csv_text(rows)))
