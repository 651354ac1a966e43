"""The leaderboard: one row per (task, hand, method) from the saved `results/<task>/<method>/table1.json`.

The hand of a row: `meta.hand` of its table1.json, else the hand of its task file (runs made before
the hand was recorded); a run with `--hand H` lives under results/<task>@H/ and names H.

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

from graspbench.report import PAPER_MEAN, read_table

PAPER_NAME = "paper (Schmidt et al. 2018)"
# Tasks whose objects and protocol are the paper's, so the paper's mean belongs beside them.
PAPER_TASKS = ("table1", "table1-quick")
HEADER = ["task", "hand", "method", "samples/object", "perturbations", "valid", "avg force closure", "fc lo", "fc hi",
          "quality", "avpp", "nominal fc", "epsilon", "failures", "commit", "date"]


def _row(path: Path, root: Path) -> dict[str, Any]:
    doc = read_table(path)
    meta, m = doc.get("meta", {}) or {}, doc["table"]["mean"]
    task_dir, method_dir = path.parent.parent.name, path.parent.name
    ci = m.get("force_closure_ci") or [None, None]
    task = str(meta.get("task", task_dir))
    return {
        "task": task, "hand": hand_of(task, meta), "method": str(meta.get("method", method_dir)),
        "samples/object": meta.get("samples_per_object"), "perturbations": meta.get("perturbations"),
        "valid": m.get("valid"), "avg force closure": m.get("force_closure"), "fc lo": ci[0], "fc hi": ci[1],
        "quality": m.get("quality"), "avpp": m.get("avpp"), "nominal fc": m.get("nominal_force_closure"),
        "epsilon": m.get("epsilon"), "failures": m.get("failures"), "commit": meta.get("commit"),
        "date": meta.get("date"), "source": str(path.relative_to(root)),
    }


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
        rows.append({"task": task, "hand": "armar3_right", "method": PAPER_NAME, "samples/object": None, "perturbations": 300,
                     "valid": PAPER_MEAN["valid"], "avg force closure": PAPER_MEAN["force_closure"],
                     "fc lo": None, "fc hi": None, "quality": PAPER_MEAN["quality"], "avpp": PAPER_MEAN["avpp"],
                     "nominal fc": None, "epsilon": None, "failures": None, "commit": None, "date": None,
                     "source": "graspbench.report.PAPER_MEAN"})

    def fc(r: dict) -> float:
        v = r["avg force closure"]
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else -1.0

    return sorted(rows, key=lambda r: (r["task"], r["hand"], -fc(r), r["method"]))


def _pct(v: Any) -> str:
    return "–" if v is None else f"{100 * float(v):.1f}%"


def _num(v: Any, fmt: str) -> str:
    return "–" if v is None else format(float(v), fmt)


def markdown(rows: list[dict[str, Any]]) -> str:
    header = ["task", "hand", "method", "samples/object", "perturbations", "valid", "avg force closure (95% CI)", "quality",
              "AVPP necessary", "nominal FC", "classical ε", "failures", "commit", "date"]
    lines = ["# Leaderboard", "",
             "Built from the `results/<task>/<method>/table1.json` files by `python -m graspbench leaderboard`; "
             "means over objects (see each table1.md); the paper row is the mean of the paper's Table I.", "",
             "| " + " | ".join(header) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * (len(header) - 3)) + "|"]
    for r in rows:
        fc = _pct(r["avg force closure"])
        if r["fc lo"] is not None and r["fc hi"] is not None:
            fc += f" [{100 * r['fc lo']:.1f}–{100 * r['fc hi']:.1f}%]"
        cells = [r["task"], r["hand"], r["method"], "–" if r["samples/object"] is None else str(r["samples/object"]),
                 "–" if r["perturbations"] is None else str(r["perturbations"]), _pct(r["valid"]), fc,
                 _num(r["quality"], ".3f"), _pct(r["avpp"]), _pct(r["nominal fc"]), _num(r["epsilon"], ".4f"),
                 "–" if r["failures"] is None else str(r["failures"]),
                 "–" if not r["commit"] else f"`{str(r['commit'])[:10]}`", "–" if not r["date"] else str(r["date"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_text(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(HEADER + ["source"])
    for r in rows:
        w.writerow(["" if r[k] is None else r[k] for k in HEADER + ["source"]])
    return buf.getvalue()


def rebuild(results_root: Path | None = None) -> tuple[Path, Path]:
    """Write `results/leaderboard.md` and `results/leaderboard.csv` from every table1.json; return both paths."""
    from graspbench.io import atomic_write_text
    from graspbench.paths import results_dir

    root = Path(results_root) if results_root is not None else results_dir()
    rows = collect(root)
    return (atomic_write_text(root / "leaderboard.md", markdown(rows)),
            atomic_write_text(root / "leaderboard.csv", csv_text(rows)))
