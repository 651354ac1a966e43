"""The browsable benchmark report: a static HTML site built from the results folder.

`build_site()` reads every `results/<task>/<method>/` folder (table1.json, samples.csv, examples.png,
provenance.json, robustness_curve.json, agreement.json where present) and writes `results/site/`: plain HTML, one CSS
file, one small script (click-to-sort tables) and images — no server, nothing fetched from the internet,
it opens from the file system. Pages:

* `index.html` — the leaderboard (every run, the paper's row marked, sortable by column), the protocol
  comparison (every quality protocol a run scored — simox, classical, soft — with both force-closure
  denominators and the quality), the robustness curves that exist, and the result folders that could not
  be read, each with its reason;
* `runs/<task>--<hand>--<method>.html` — per-object Table I of the headline protocol beside the paper's
  values, per-object bar charts with 95% CIs, the protocols side by side (means and per object, both
  denominators) with their recorded values, the dynamic hold test (the hold rate, and from agreement.json
  each analytic score's ROC AUC against holding with its 95% CI, the confusion table of force closure
  against holding and the ROC curves), the robustness curve, the example grid, provenance.

The leaderboard's "holds" column is each run's hold rate (`graspbench.leaderboard.hold_rate`); a run
without the hold test (an older table, or the test off) shows "—" there and no hold section.

Tables written before the protocol set (no "protocols" in table1.json) show their one protocol; the
denominator that leaves colliding copies out is then derived from samples.csv, and every other protocol
is "not recorded in this run".

A folder whose table1.json is corrupt, or missing with no sign of a run, is listed as broken; one without
table1.json but with evaluation chunks or a run's `.lock` is listed as incomplete (an interrupted or
running run); everything else still builds. The output depends only on the results (no dates of its
own), so rebuilding unchanged results changes no file: a file is written only when its bytes change,
and every picture is keyed by the content of its inputs (`graspbench.site_plots`), so a rebuild after
one run changed redraws that run's pictures only. Only runs of the paper's tasks with the paper's hand
(`table1`, `table1-quick` with ARMAR-III) are set beside the paper's Table I. Nothing here prints; the
CLI does.
"""

from __future__ import annotations

import csv
import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspbench.report import (COLUMNS, FC_FOOTNOTE, PAPER_HAND, PAPER_MEAN, PAPER_TABLE1, PAPER_TASKS,
                               PROTOCOL_METRICS, protocol_dicts, protocol_label, protocol_value, read_table,
                               table_protocols)
from graspbench.site_plots import (PictureCache, bars_inputs, curves_inputs, draw_bars, draw_curves, draw_examples,
                                   draw_roc, examples_inputs, roc_inputs)

SKIP_FOLDERS = ("benchmarks", "site")
COPIED_FILES = ("table1.json", "table1.csv", "provenance.json", "robustness_curve.json", "agreement.json")
MISSING = "—"  # what a cell shows for a value that is not there (never Python's None)

# A dozen lines of plain JavaScript instead of a vendored library: the only behaviour needed is
# "click a header, sort the rows by that column" (numbers by their data-v value, empty cells last).
SORT_JS = """\
// Click a column header of a table.sortable to sort its rows (again: reverse). Cells sort by their
// data-v attribute (a number; "" = no value, always last), else by their text. A header's column is its
// data-col attribute (two header rows: group headers span several columns and do not sort), else its index.
document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.tHead.querySelectorAll("th");
  Array.prototype.forEach.call(heads, function (th) {
    if (th.colSpan > 1) { return; }
    var col = th.hasAttribute("data-col") ? parseInt(th.getAttribute("data-col"), 10) : th.cellIndex;
    th.addEventListener("click", function () {
      var asc = th.getAttribute("aria-sort") !== "ascending";
      Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("aria-sort"); });
      th.setAttribute("aria-sort", asc ? "ascending" : "descending");
      var key = function (row) {
        var c = row.cells[col], v = c.getAttribute("data-v");
        return v === null ? c.textContent.trim().toLowerCase() : (v === "" ? null : parseFloat(v));
      };
      var body = table.tBodies[0];
      Array.prototype.slice.call(body.rows).sort(function (a, b) {
        var x = key(a), y = key(b);
        if (x === null || y === null) { return x === y ? 0 : (x === null ? 1 : -1); }
        var r = (typeof x === "number" && typeof y === "number") ? x - y : String(x).localeCompare(String(y));
        return asc ? r : -r;
      }).forEach(function (row) { body.appendChild(row); });
    });
  });
});
"""

CSS = """\
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 0 auto; max-width: 1600px;
       padding: 0 1.2em 3em; color: #1d2125; line-height: 1.45; }
header { border-bottom: 2px solid #2f6f9f; margin-bottom: 1em; }
h1 { font-size: 1.5em; margin: 0.6em 0 0.2em; } h2 { font-size: 1.2em; margin-top: 1.8em; color: #2f6f9f; }
nav a { margin-right: 1em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.6em 0; }
th, td { border: 1px solid #d5dbe0; padding: 0.25em 0.5em; text-align: right; white-space: nowrap; }
th { background: #eef3f7; text-align: left; white-space: normal; vertical-align: bottom; min-width: 3.5em; }
td.l { text-align: left; }
div.wide { overflow-x: auto; }
tfoot td { font-weight: 600; border-top: 2px solid #9aa7b1; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th::after { content: " \\2195"; color: #9aa7b1; font-size: 0.8em; }
table.sortable th.group { cursor: default; text-align: center; } table.sortable th.group::after { content: ""; }
td.l.wrap, td.task { white-space: normal; } span.nw { white-space: nowrap; }
table.stack span.ci, table.stack span.paper { display: block; }
span.badge.alt { background: #7b4173; }
td.nr { white-space: normal; color: #66727c; font-size: 0.9em; min-width: 5em; }
table.sortable th[aria-sort="ascending"]::after { content: " \\2191"; color: #1d2125; }
table.sortable th[aria-sort="descending"]::after { content: " \\2193"; color: #1d2125; }
tr.paper td { background: #fff6d6; font-style: italic; }
span.badge { background: #c58a00; color: white; border-radius: 3px; padding: 0 0.35em; font-size: 0.75em; white-space: nowrap;
             font-style: normal; margin-left: 0.3em; }
span.ci, span.paper { color: #66727c; font-size: 0.9em; }
span.dagger { color: #c58a00; font-weight: 600; cursor: help; }
.broken { background: #fde8e8; border-left: 4px solid #c0392b; padding: 0.4em 0.8em; }
.incomplete { background: #fff4e0; border-left: 4px solid #c58a00; padding: 0.4em 0.8em; }
.note { color: #4a555e; font-size: 0.9em; max-width: 70em; }
img.plot { max-width: 100%; border: 1px solid #e3e8ec; }
dl.prov { display: grid; grid-template-columns: max-content auto; gap: 0.15em 1em; font-size: 0.85em; }
dl.prov dt { font-weight: 600; } dl.prov dd { margin: 0; font-family: ui-monospace, monospace; word-break: break-all; }
code { background: #f3f5f7; padding: 0 0.2em; }
"""


class SiteError(Exception):
    """The site cannot be written at all (its folder is not writable); broken results never raise."""


@dataclass
class Run:
    """One readable results folder: its table1.json (`doc`), derived numbers, and where it goes. `method`:
    the name shown (the recorded `method_name` of a plug-in, else the folder's name); the page is named
    by the folder."""

    task: str
    method: str
    hand: str
    folder: Path
    doc: dict[str, Any]
    denominators: dict[str, Any] | None = None
    curve: dict[str, Any] | None = None
    agreement: dict[str, Any] | None = None  # agreement.json (graspbench.physics.agreement), where present
    problems: list[str] = field(default_factory=list)

    @property
    def slug(self) -> str:
        return f"{self.task}--{self.hand}--{self.folder.name}"

    @property
    def page(self) -> str:
        return f"runs/{self.slug}.html"

    @property
    def meta(self) -> dict[str, Any]:
        return self.doc.get("meta", {}) or {}

    @property
    def table(self) -> dict[str, Any]:
        return self.doc["table"]

    @property
    def protocols(self) -> list[str]:
        """The protocols the run scored, headline first (one for a table from before the protocol set)."""
        return table_protocols(self.table, self.meta)

    def value(self, row: dict[str, Any], protocol: str, metric: str) -> tuple[Any, Any]:
        """(value, ci) of a PROTOCOL_METRICS `metric` of `protocol` in a table row (`row["object"]` names
        it); for an older table, the headline's left-out denominator comes from samples.csv (no CI)."""
        v, ci = protocol_value(row, protocol, metric, self.table, self.meta)
        if v is None and metric == "force_closure_valid" and protocol == self.protocols[0] and self.denominators:
            d = (self.denominators["mean"] if row.get("object") == "mean"
                 else self.denominators["objects"].get(row.get("object"), {}))
            v, ci = d.get("valid"), None
        return v, ci

    @property
    def hold_rate(self) -> float | None:
        """The run's hold rate (mean over objects), None without the hold test (`leaderboard.hold_rate`)."""
        from graspbench.leaderboard import hold_rate

        return hold_rate(self.doc)

    @property
    def hold_run(self) -> bool:
        """Whether the run was made with the dynamic hold test (`meta.hold.enabled`)."""
        hold = self.meta.get("hold")
        return isinstance(hold, dict) and bool(hold.get("enabled"))

    @property
    def scope(self) -> dict[str, Any]:
        """{"objects", "n_objects", "as_written"}: what the run evaluated (`graspbench.leaderboard.run_scope`)."""
        from graspbench.leaderboard import run_scope

        return run_scope(self.doc)

    @property
    def beside_paper(self) -> bool:
        """Whether the paper's Table I belongs beside this run: the paper's task and the paper's hand."""
        return self.task in PAPER_TASKS and self.hand == PAPER_HAND


@dataclass
class Broken:
    """A results folder that could not be read, with the reason (shown on the index). `kind`: "broken"
    (corrupt, or no table1.json and no sign of a run) or "incomplete" (no table1.json yet, but a run's
    evaluation chunks or `.lock` are there: interrupted, or still running)."""

    folder: str
    reason: str
    kind: str = "broken"


@dataclass
class SiteResult:
    """A built site. `broken` and `incomplete`: the folders that are not runs; `files`: every file of
    this build; `written`: those whose bytes changed (the rest were left untouched); `drawn` / `reused`:
    the site-relative paths of the pictures drawn / reused by key (`graspbench.site_plots`)."""

    path: Path  # index.html
    runs: list[Run]
    broken: list[Broken]
    files: list[Path]
    incomplete: list[Broken] = field(default_factory=list)
    written: list[Path] = field(default_factory=list)
    drawn: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------- reading the results
def _hand_of(task_name: str, meta: dict[str, Any]) -> str:
    if meta.get("hand"):
        return str(meta["hand"])
    try:
        from graspbench.tasks import load_task

        return str(load_task(task_name).config["hand"])
    except Exception:
        return "unknown-hand"


def fc_denominators(samples_csv: Path, perturbations: int) -> dict[str, Any]:
    """Average Force Closure per object under both denominators, from a run's samples.csv.

    A sample's robustness is n_fc / N (N = `perturbations`, copies that start in collision count as
    failures); with its `perturbation_collisions` n_col, the rate over collision-free copies is
    n_fc / (N − n_col) (0 when every copy collided). Invalid and failed samples count 0 in both, as in
    Table I. Returns {"objects": {name: {"all", "valid", "samples"}}, "mean": {"all", "valid"},
    "unrecoverable": samples whose n_fc is not a whole number (then "valid" is None for that object)}."""
    N = int(perturbations)
    per: dict[str, list[tuple[float, float | None]]] = {}
    bad = 0
    with Path(samples_csv).open(newline="") as f:
        for r in csv.DictReader(f):
            ok = r.get("status") == "ok" and r.get("valid") == "True"
            rob = float(r.get("robustness") or 0.0) if ok else 0.0
            a, v = rob, 0.0
            if ok and N > 0:
                nfc = rob * N
                if abs(nfc - round(nfc)) > 1e-2:
                    bad += 1
                    v = None
                else:
                    nv = N - int(r.get("perturbation_collisions") or 0)
                    v = round(nfc) / nv if nv > 0 else 0.0
            elif ok:
                v = rob  # no perturbations: robustness is the nominal force closure, both denominators agree
            per.setdefault(r["object"], []).append((a, v))
    objects = {}
    for name, vals in per.items():
        alls = [a for a, _ in vals]
        valids = [v for _, v in vals]
        objects[name] = {"all": float(np.mean(alls)), "samples": len(vals),
                         "valid": None if any(v is None for v in valids) else float(np.mean(valids))}
    va = [o["valid"] for o in objects.values()]
    mean = {"all": float(np.mean([o["all"] for o in objects.values()])) if objects else None,
            "valid": float(np.mean(va)) if va and all(v is not None for v in va) else None}
    return {"objects": objects, "mean": mean, "unrecoverable": bad}


def _run_traces(folder: Path) -> list[str]:
    """What shows that a run started writing `folder`: its `.lock`, evaluation chunks (empty: none)."""
    traces = [".lock"] if (folder / ".lock").is_file() else []
    chunks = folder / "chunks"
    if chunks.is_dir() and any(chunks.glob("*.json")):
        traces.append(f"{sum(1 for _ in chunks.glob('*.json'))} evaluation chunks")
    return traces


def collect_runs(results_root: Path) -> tuple[list[Run], list[Broken]]:
    """Every `<task>/<method>/` folder under `results_root`: readable runs and the rest (`Broken`, with
    kind "incomplete" for a run that has not written its table1.json yet)."""
    from graspbench.robustness_curve import read_curve

    root = Path(results_root)
    runs, broken = [], []
    if not root.is_dir():
        return runs, broken
    for task_dir in sorted(p for p in root.iterdir() if p.is_dir() and p.name not in SKIP_FOLDERS
                           and not p.name.startswith(".")):
        for folder in sorted(p for p in task_dir.iterdir() if p.is_dir() and not p.name.startswith(".")):
            rel = f"{task_dir.name}/{folder.name}"
            path = folder / "table1.json"
            if not path.is_file():
                traces = _run_traces(folder)
                if traces:
                    broken.append(Broken(rel, "incomplete: no table1.json yet (" + ", ".join(traces) + "): the run was "
                                         "interrupted or is still running; run it again to finish it",
                                         "incomplete"))
                else:
                    broken.append(Broken(rel, "table1.json missing"))
                continue
            try:
                doc = read_table(path)
                if not isinstance(doc["table"].get("objects"), list):
                    raise ValueError("table.objects is not a list")
            except Exception as exc:
                broken.append(Broken(rel, f"table1.json unreadable: {type(exc).__name__}: {exc}"[:300]))
                continue
            meta = doc.get("meta", {}) or {}
            label = str(meta.get("method_name") or folder.name)  # a plug-in's own name, as in leaderboard.md
            run = Run(str(meta.get("task", task_dir.name)), label, _hand_of(task_dir.name, meta), folder, doc)
            samples = folder / "samples.csv"
            if samples.is_file() and meta.get("perturbations") is not None:
                try:
                    run.denominators = fc_denominators(samples, int(meta["perturbations"]))
                    for row in doc["table"]["objects"]:
                        d = run.denominators["objects"].get(row["object"])
                        if d is not None and _num(row.get("force_closure")) is not None \
                                and abs(d["all"] - row["force_closure"]) > 1e-4:
                            run.problems.append(f"{row['object']}: samples.csv gives Average Force Closure "
                                                f"{d['all']:.4f}, table1.json {row['force_closure']:.4f}")
                except Exception as exc:
                    run.problems.append(f"samples.csv unreadable ({type(exc).__name__}: {exc})")
            else:
                run.problems.append("samples.csv missing: the per-sample collision counts are not available")
            curve = folder / "robustness_curve.json"
            if curve.is_file():
                try:
                    run.curve = read_curve(curve)
                except Exception as exc:
                    run.problems.append(f"robustness_curve.json unreadable: {exc}")
            agreement = folder / "agreement.json"
            if agreement.is_file():
                try:
                    doc_a = json.loads(agreement.read_text())
                    if not isinstance(doc_a, dict) or not isinstance(doc_a.get("predictors"), list):
                        raise ValueError("not an agreement table (no \"predictors\" list)")
                    run.agreement = doc_a
                except Exception as exc:
                    run.problems.append(f"agreement.json unreadable: {type(exc).__name__}: {exc}"[:300])
            runs.append(run)
    return runs, broken


# ---------------------------------------------------------------------- HTML helpers
def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _t(v: Any) -> str:
    """A value as page text: `MISSING` for None or "", never "None"."""
    return MISSING if v is None or v == "" else str(v)


def _fmt(kind: str, v: Any) -> str:
    v = _num(v)
    if v is None:
        return MISSING
    return {"rate": f"{100 * v:.1f}%", "score": f"{v:.3f}", "epsilon": f"{v:.4f}", "mm": f"{v:.1f} mm"}.get(
        kind, str(int(v)))


def _td(v: Any, kind: str, extra: str = "", cls: str = "") -> str:
    """A numeric cell sorted by its raw value (data-v), showing the formatted value and `extra` HTML."""
    n = _num(v)
    c = f' class="{cls}"' if cls else ""
    return f'<td{c} data-v="{"" if n is None else repr(n)}">{_fmt(kind, v)}{extra}</td>'


def _ci(kind: str, ci: Any) -> str:
    if not isinstance(ci, (list, tuple)) or len(ci) != 2 or _num(ci[0]) is None or _num(ci[1]) is None:
        return ""
    return f' <span class="ci">[{_fmt(kind, ci[0])}–{_fmt(kind, ci[1])}]</span>'


def _page(title: str, body: str, depth: int) -> str:
    up = "../" * depth
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{_e(title)}</title>\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f'<link rel="icon" href="data:,">\n<link rel="stylesheet" href="{up}style.css">\n</head>\n<body>\n'
            f'<header><h1>{_e(title)}</h1><nav><a href="{up}index.html">Leaderboard</a>'
            f'<a href="{up}index.html#protocols">Protocol comparison</a><a href="{up}index.html#curves">Robustness '
            f'curves</a></nav></header>\n{body}\n<script src="{up}sort.js"></script>\n</body>\n</html>\n')


# ---------------------------------------------------------------------- pages
def _task_cell(r: Run) -> str:
    """The task's name, which may break after its "@" (a task run with another hand:
    table1-quick@leap_hand_right), and the mark of a run that is not its task as written."""
    mark = ("" if r.scope["as_written"] else
            ' <span class="dagger as-written" title="not its task as written: the evaluation objects, samples or '
            'copies differ from the task file’s">‡</span>')
    name = "@<wbr>".join(f'<span class="nw">{_e(part)}</span>' for part in r.task.split("@"))
    return f'<td class="l task">{name}{mark}</td>'


def _method_cell(r: Run) -> str:
    """The method's name, linked to its page."""
    return f'<td class="l"><a href="{_e(r.page)}">{_e(r.method)}</a></td>'


def _leaderboard(runs: list[Run]) -> str:
    """The leaderboard table: narrow enough for a 1,400 px window (nominal FC, classical ε, commit and
    date are on each run's page; the CI sits under its value)."""
    from graspbench.leaderboard import NOT_AS_WRITTEN, PAPER_NAME

    head = ["task", "hand", "method", "objects", "samples / object", "copies", "valid", "avg force closure [95% CI]",
            "FC, colliding copies left out", "quality", "AVPP necessary", "holds", "failures", "protocol"]
    lines = ['<div class="wide"><table class="sortable stack" id="leaderboard"><thead><tr>'
             + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead><tbody>"]

    entries: list[tuple[tuple, str]] = []  # (task, -force closure, method): the order of leaderboard.md
    for r in runs:
        m, meta = r.table["mean"], r.meta
        den = r.value(m, r.protocols[0], "force_closure_valid")[0]
        entries.append(((r.task, -(_num(m.get("force_closure")) or -1.0), r.method),
            "<tr>" + _task_cell(r) + f'<td class="l">{_e(r.hand)}</td>' + _method_cell(r)
            + _td(r.scope["n_objects"], "count")
            + _td(meta.get("samples_per_object"), "count") + _td(meta.get("perturbations"), "count")
            + _td(m.get("valid"), "rate") + _td(m.get("force_closure"), "rate", _ci("rate", m.get("force_closure_ci")))
            + (_td(den, "rate") if den is not None else '<td data-v="">not recorded</td>')
            + _td(m.get("quality"), _score_kind(r.protocols[0], r)) + _td(m.get("avpp"), "rate")
            + _td(r.hold_rate, "rate") + _td(m.get("failures"), "count")
            + f'<td class="l" title="scored: {_e(", ".join(r.protocols))}">{_e(r.protocols[0])}'
            + (f' <span class="ci">+{len(r.protocols) - 1} more</span>' if len(r.protocols) > 1 else "") + "</td></tr>"))
    for task in sorted({r.task for r in runs} & set(PAPER_TASKS)):
        entries.append(((task, -PAPER_MEAN["force_closure"], PAPER_NAME),
            f'<tr class="paper"><td class="l">{_e(task)}</td><td class="l">{_e(PAPER_HAND)}</td>'
            f'<td class="l wrap" title="{_e(PAPER_NAME)}">Schmidt et al. 2018<span class="badge">paper</span></td>'
            + _td(len(PAPER_TABLE1), "count") + '<td data-v="256">256</td><td data-v="300">300</td>'
            + _td(PAPER_MEAN["valid"], "rate") + _td(PAPER_MEAN["force_closure"], "rate", _DAGGER)
            + _td(PAPER_MEAN["force_closure"], "rate", _DAGGER) + _td(PAPER_MEAN["quality"], "score")
            + _td(PAPER_MEAN["avpp"], "rate") + f'<td data-v="">{MISSING}</td><td data-v="">{MISSING}</td>'
            '<td class="l">Simox</td></tr>'))
    lines += [h for _, h in sorted(entries, key=lambda e: e[0])]
    lines.append("</tbody></table></div>")
    notes = ["Each run’s headline protocol (column “protocol”; every protocol it scored: the protocol comparison "
             "below); “copies”: the displaced copies per grasp; “holds”: the hold rate, the share of samples "
             "whose nominal grasp holds in MuJoCo’s dynamic hold test, mean over objects (— : a run without the "
             "test; how well each analytic score predicts holding: on each run’s page). Nominal FC, classical ε, "
             "commit and date: on each run’s page.", FC_FOOTNOTE]
    if any(not r.scope["as_written"] for r in runs):
        notes.append(NOT_AS_WRITTEN)
    lines.append('<p class="note">' + " ".join(_e(n) for n in notes) + "</p>")
    return "\n".join(lines)


_DAGGER = ' <span class="dagger" title="definition not given in the paper">†</span>'
_NOT_RECORDED = '<td data-v="" class="nr">not recorded in this run</td>'
PROTOCOL_ORDER = ("simox", "classical", "soft")


def _protocol_names(runs: list[Run]) -> list[str]:
    names = list(dict.fromkeys(p for r in runs for p in r.protocols))
    return [p for p in PROTOCOL_ORDER if p in names] + [p for p in names if p not in PROTOCOL_ORDER] or ["simox"]


def _score_kind(name: str, run: Run | None = None) -> str:
    d = protocol_dicts(run.meta if run else {}).get(name)
    simox = d.get("measure") == "simox" if d else name == "simox"
    return "score" if simox else "epsilon"


def _protocols(runs: list[Run]) -> str:
    """Every run under every protocol: two header rows (a protocol over its three columns)."""
    names = _protocol_names(runs)
    sub = (("force_closure", "FC, colliding = failure"), ("force_closure_valid", "FC, colliding left out"),
           ("quality", "quality"))
    fixed = ["task", "hand", "method", "headline protocol"]
    row1 = "".join(f'<th rowspan="2" data-col="{i}">{_e(h)}</th>' for i, h in enumerate(fixed)) + "".join(
        f'<th class="group" colspan="{len(sub)}">{_e(p)}</th>' for p in names)
    row2 = "".join(f'<th data-col="{len(fixed) + j * len(sub) + i}">{_e(h)}</th>' for j, _p in enumerate(names)
                   for i, (_k, h) in enumerate(sub))
    out = ['<div class="wide"><table class="sortable" id="protocols"><thead>'
           f"<tr>{row1}</tr><tr>{row2}</tr></thead><tbody>"]
    for r in sorted(runs, key=lambda r: (r.task, r.hand, r.method)):
        m = r.table["mean"]
        cells = []
        for p in names:
            for k, _h in sub:
                v, _ci = r.value(m, p, k) if p in r.protocols else (None, None)
                cells.append(_td(v, _score_kind(p, r) if k == "quality" else "rate") if v is not None
                             else _NOT_RECORDED)
        out.append("<tr>" + _task_cell(r) + f'<td class="l">{_e(r.hand)}</td>' + _method_cell(r)
                   + f'<td class="l">{_e(r.protocols[0])}</td>' + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "\n".join(out)


def _protocol_section(run: Run) -> list[str]:
    """The run page's protocols side by side: means with CIs, per object (both denominators, quality),
    and the recorded values of every protocol."""
    t, names = run.table, run.protocols
    metrics = [(k, h, kind) for k, h, kind, _src in PROTOCOL_METRICS]
    body = ['<h2 id="protocols">Quality protocols side by side</h2>',
            '<p class="note">Every protocol scored on the same executed grasps and the same displaced copies (one '
            "closing per pose). Average Force Closure with displaced copies that start in collision counted as "
            "failures (Simox’s <code>forceClosureRateCol</code>) and left out (Simox’s "
            "<code>forceClosureRate</code>). Quality: Simox’s for simox, the Ferrari–Canny ε for classical and "
            "soft." + (" " + _e(FC_FOOTNOTE) if run.beside_paper else "") + "</p>"]
    body.append('<table class="sortable" id="protocol-means"><thead><tr><th>protocol</th>'
                + "".join(f"<th>{_e(h)}</th>" for _k, h, _kind in metrics) + "</tr></thead><tbody>")
    p_mean = t.get("paper", {}).get("mean", {}) if run.beside_paper else {}
    if p_mean and "simox" in names:
        body.append('<tr class="paper"><td class="l">paper (Schmidt et al. 2018, Simox)<span class="badge">paper'
                    "</span></td>" + _td(p_mean.get("force_closure"), "rate", _DAGGER)
                    + _td(p_mean.get("force_closure"), "rate", _DAGGER) + '<td data-v="">–</td>'
                    + _td(p_mean.get("quality"), "score") + "</tr>")
    for p in names:
        cells = []
        for k, _h, kind in metrics:
            v, ci = run.value(t["mean"], p, k)
            kind = _score_kind(p, run) if k == "quality" else kind
            cells.append(_td(v, kind, _ci(kind, ci)) if v is not None else '<td data-v="">not recorded</td>')
        label = protocol_label(p, run.meta) + (" — headline" if p == names[0] else "")
        body.append(f'<tr><td class="l">{_e(label)}</td>' + "".join(cells) + "</tr>")
    body.append("</tbody></table>")
    if len(names) > 1 or isinstance(t.get("protocols"), list):
        head = ["object"] + [f"{p}: {lab}" for p in names for lab in ("FC, colliding = failure", "FC, colliding left out",
                                                                       "quality")]
        body.append('<div class="wide"><table class="sortable" id="protocol-objects"><thead><tr>'
                    + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr></thead><tbody>")

        def row(r: dict) -> str:
            cells = [f'<td class="l">{_e(r["object"])}</td>']
            for p in names:
                for k in ("force_closure", "force_closure_valid", "quality"):
                    v, _ci = run.value(r, p, k)
                    kind = _score_kind(p, run) if k == "quality" else "rate"
                    cells.append(_td(v, kind) if v is not None else '<td data-v="">not recorded</td>')
            return "<tr>" + "".join(cells) + "</tr>"

        body += [row(r) for r in t["objects"]]
        body.append("</tbody><tfoot>" + row(t["mean"]) + "</tfoot></table></div>")
    dicts = protocol_dicts(run.meta)
    if dicts:
        fields = list(dict.fromkeys(k for p in names if p in dicts for k in dicts[p] if k != "name"))
        body.append('<p class="note">The recorded values of each protocol (<code>QualityProtocol.to_dict()</code>):</p>'
                    '<table id="protocol-values"><thead><tr><th>field</th>'
                    + "".join(f"<th>{_e(p)}</th>" for p in names if p in dicts) + "</tr></thead><tbody>"
                    + "".join(f'<tr><td class="l">{_e(f)}</td>'
                              + "".join(f'<td class="l"><code>{_e(_t(dicts[p].get(f)))}</code></td>'
                                        for p in names if p in dicts) + "</tr>" for f in fields)
                    + "</tbody></table>")
    else:
        others = [p for p in PROTOCOL_ORDER if p not in names]
        body.append(f'<p class="note">This run was written before the protocol set: protocol '
                    f"<code>{_e(names[0])}</code> only; {_e(', '.join(others))}: not recorded in this run. Its "
                    "protocol values were not recorded.</p>")
    return body


def _curve_table(curve: dict[str, Any]) -> str:
    rows = ['<table><thead><tr><th>scale</th><th>bounds</th><th>FC rate (colliding = failure) [95% CI]</th>'
            '<th>FC rate (colliding left out) [95% CI]</th><th>copies starting in collision</th></tr></thead><tbody>']
    for p in curve["points"]:
        rows.append(f'<tr><td>{p["scale"]:g}×</td><td>±{p["pos_bound_mm"]:.1f} mm / ±{p["ori_bound_deg"]:.2f}°</td>'
                    + _td(p["rate_all"], "rate", _ci("rate", p.get("rate_all_ci")))
                    + _td(p["rate_valid"], "rate", _ci("rate", p.get("rate_valid_ci")))
                    + _td(p.get("collision_share"), "rate") + "</tr>")
    rows.append("</tbody></table>")
    return "\n".join(rows)


def _curve_note(curve: dict[str, Any]) -> str:
    from graspbench.robustness_curve import size_label

    tr = curve.get("table_robustness_same_grasps")
    extra = (f" On the same grasps the run's own Average Force Closure ({curve.get('table_perturbations')} copies at 1×, "
             f"Table I's stream) was {100 * tr:.1f}%." if _num(tr) is not None else "")
    mism = curve.get("mismatches") or []
    checked = curve.get("checked_against_samples_csv")
    chk = (f" Re-executed grasps checked against samples.csv: {checked}, disagreeing: {len(mism)}."
           if curve.get("source") == "recompute" else "")
    return (f'<p class="note">Size: {_e(size_label(curve))}; seed {_e(_t(curve.get("seed")))}. Rates are over valid '
            f"grasps only.{_e(extra)}{_e(chk)}</p>")


def _run_page(run: Run, images: dict[str, str]) -> str:
    t, meta = run.table, run.meta
    paper = t.get("paper", {}) if run.beside_paper else {}  # the paper's values are ARMAR-III's on its tasks
    p_obj, p_mean = paper.get("objects", {}), paper.get("mean", {})
    den = run.denominators or {}
    cols = {c.key: c for c in COLUMNS}
    names = run.protocols
    simox_head = _score_kind(names[0], run) == "score"
    with_paper = run.beside_paper
    pp = " (paper)" if with_paper else ""
    fc_paper = " (paper †)" if simox_head and with_paper else ""
    head = (["object", "samples", cols["valid"].header + pp,
             "Average Force Closure, colliding copies = failures" + fc_paper,
             "Average Force Closure, colliding copies left out" + fc_paper,
             cols["quality"].header + (pp if simox_head else ""), cols["avpp"].header + pp,
             "nominal FC", "classical ε"] + (["holds"] if run.hold_run else []) + ["AVPP distance", "failures"])
    scope = run.scope
    objects = f"{scope['n_objects']} objects"
    if not scope["as_written"]:
        objects += " (not its task as written: a subset or modified run)"
    body = [f'<p class="note">Task <code>{_e(run.task)}</code>, hand <code>{_e(run.hand)}</code>, method '
            f'<code>{_e(run.method)}</code>: {_e(objects)}, {_e(_t(meta.get("samples_per_object")))} samples per '
            f'object, {_e(_t(meta.get("perturbations")))} displaced copies per grasp, quality protocols '
            f'<code>{_e(", ".join(names))}</code> (the table below is the headline, <code>{_e(names[0])}</code>; '
            '<a href="#protocols">all side by side</a>). '
            + ("Each cell: ours, its 95% bootstrap CI, and the paper’s value on the paper’s object of that name (ours "
               "are graspbench’s stand-ins; for orientation, not an exact match; the paper’s force closure and quality "
               "are Simox’s, so they stand beside the simox protocol only). " if with_paper else
               "Each cell: the value and its 95% bootstrap CI. The paper’s values are not shown: they belong to the "
               f"paper’s tasks ({', '.join(PAPER_TASKS)}) with its hand ({PAPER_HAND}). ")
            + (f"Hold rate (MuJoCo’s dynamic hold test, mean over objects): {_fmt('rate', run.hold_rate)}; "
               '<a href="#hold">how well each analytic score predicts it</a>. ' if run.hold_run else "")
            + "Click a header to sort.</p>"]
    for prob in run.problems:
        body.append(f'<p class="broken">{_e(prob)}</p>')
    body.append(f'<h2 id="table">Table I: per-object results beside the paper (protocol {_e(names[0])})</h2>'
                if with_paper else f'<h2 id="table">Per-object results (protocol {_e(names[0])})</h2>')
    body.append('<div class="wide"><table class="sortable stack" id="objects"><thead><tr>' + "".join(f"<th>{_e(h)}</th>" for h in head)
                + "</tr></thead><tbody>")

    def row(r: dict, p: dict, cls: str = "") -> str:
        cells = [f'<td class="l">{_e(r["object"])}</td>', _td(r.get("samples"), "count")]
        for k, pk in (("valid", "valid"), ("force_closure", "force_closure"), ("force_closure_valid", "force_closure"),
                      ("quality", "quality"), ("avpp", "avpp")):
            kind = _score_kind(names[0], run) if k == "quality" else cols[k].kind
            v, ci = (r.get(k), r.get(f"{k}_ci")) if k != "force_closure_valid" else run.value(r, names[0], k)
            shown = pk in ("valid", "avpp") or simox_head
            mark = _DAGGER if pk == "force_closure" else ""
            extra = _ci(kind, ci) + (f' <span class="paper">paper {_fmt(kind, p[pk])}{mark}</span>'
                                     if shown and pk in p else "")
            cells.append(_td(v, kind, extra) if v is not None or k != "force_closure_valid"
                         else '<td data-v="">not recorded</td>')
        cells += [_td(r.get("nominal_force_closure"), "rate"), _td(r.get("epsilon"), "epsilon")]
        if run.hold_run:
            cells.append(_td(r.get("hold"), "rate", _ci("rate", r.get("hold_ci"))))
        cells += [_td(r.get("avpp_distance_mm"), "mm"), _td(r.get("failures"), "count")]
        return f'<tr{cls}>' + "".join(cells) + "</tr>"

    for r in t["objects"]:
        body.append(row(r, p_obj.get(r["object"], {})))
    body.append("</tbody><tfoot>" + row(t["mean"], p_mean, ' class="mean"') + "</tfoot></table></div>")
    if simox_head and with_paper:
        body.append(f'<p class="note">{_e(FC_FOOTNOTE)}</p>')
    if "bars" in images:
        body.append('<h2 id="bars">Per object, with 95% confidence intervals</h2>'
                    f'<img class="plot" src="{_e(images["bars"])}" alt="per-object bar charts of {_e(run.slug)}">')
    body += _protocol_section(run)
    body += _hold_section(run, images)
    legacy = not isinstance(t.get("protocols"), list)  # else both denominators of every protocol are above
    if legacy and den.get("objects"):
        body.append('<h2 id="denominators">The two force-closure denominators (derived)</h2>')
        body.append('<p class="note">Average Force Closure with displaced copies that start in collision counted as '
                    "failures (the table above) and with them left out, per object; derived from each "
                    "sample’s robustness and collision count in samples.csv (this table1.json is older than the "
                    "protocol set). Other quality protocols (" + _e(", ".join(_other_protocols(run)))
                    + "): not recorded in this run.</p>")
        body.append('<table class="sortable"><thead><tr><th>object</th><th>colliding = failure</th>'
                    "<th>colliding left out</th><th>difference</th></tr></thead><tbody>")
        for name, d in den["objects"].items():
            diff = None if d["valid"] is None else d["valid"] - d["all"]
            body.append(f'<tr><td class="l">{_e(name)}</td>' + _td(d["all"], "rate") + _td(d["valid"], "rate")
                        + _td(diff, "rate") + "</tr>")
        m = den["mean"]
        diff = None if m["valid"] is None or m["all"] is None else m["valid"] - m["all"]
        body.append("</tbody><tfoot><tr><td class=\"l\">mean</td>" + _td(m["all"], "rate") + _td(m["valid"], "rate")
                    + _td(diff, "rate") + "</tr></tfoot></table>")
        if den.get("unrecoverable"):
            body.append(f'<p class="broken">{den["unrecoverable"]} samples: the count of force-closure copies is not '
                        "a whole number of the recorded perturbations; their objects show “not recorded”.</p>")
    elif legacy:
        body.append('<p class="note">The denominator that leaves colliding copies out: not recorded in this run '
                    "(an older table1.json and no samples.csv).</p>")
    body.append('<h2 id="curve">Robustness curve</h2>')
    if run.curve is not None and "curve" in images:
        body.append(f'<img class="plot" src="{_e(images["curve"])}" alt="robustness curve of {_e(run.slug)}">')
        body.append(_curve_table(run.curve) + _curve_note(run.curve))
    else:
        body.append(f'<p class="note">No robustness curve for this run. Compute one with <code>python -m graspbench '
                    f"robustness-curve --task {_e(run.task)} --method {_e(meta.get('method', run.method))}</code> "
                    "(add <code>--recompute</code> when the evaluation chunks under data/ are not there).</p>")
    body.append('<h2 id="examples">Example grasps</h2>')
    if "examples" in images:
        body.append('<p class="note">One sample per object (the lowest-index valid grasp AVPP moved, else the lowest '
                    "valid one: not chosen by score). Dashed violet: the method’s grasp; blue arrow, orange dot: the "
                    "executed grasp after AVPP; below each, the hand closed on the object.</p>"
                    f'<img class="plot" src="{_e(images["examples"])}" alt="example grasps of {_e(run.slug)}">')
    else:
        body.append('<p class="note">No examples.png in this results folder.</p>')
    body.append('<h2 id="provenance">Provenance</h2><dl class="prov">')
    for k in sorted(meta):
        v = meta[k]
        body.append(f"<dt>{_e(k)}</dt><dd>{_e(json.dumps(v, sort_keys=True) if isinstance(v, (dict, list)) else _t(v))}</dd>")
    body.append("</dl>")
    links = " · ".join(f'<a href="{_e(f)}">{_e(Path(f).name)}</a>' for f in images.get("files", []))
    body.append(f'<p class="note">Files: {links}. Per-sample records: <code>results/{_e(run.task)}/'
                f"{_e(run.folder.name)}/samples.csv</code> in the repository.</p>")
    return _page(f"{run.task} · {run.hand} · {run.method}", "\n".join(body), 1)


def _hold_section(run: Run, images: dict[str, Any]) -> list[str]:
    """The run page's dynamic hold test: the hold rate and, from agreement.json, each analytic score's
    ROC AUC against holding (95% CI), the confusion table of nominal force closure against holding and
    the ROC picture. Nothing for a run without the hold test and without agreement.json."""
    a = run.agreement
    if a is None and not run.hold_run:
        return []
    body = ['<h2 id="hold">Dynamic hold test: how well each analytic score predicts holding</h2>']
    rate = (f"Hold rate: {_fmt('rate', run.hold_rate)} (mean over objects of the share of samples whose nominal "
            "grasp holds; invalid, untested or diverged samples count as dropped). " if run.hold_run else "")
    if a is None:
        body.append(f'<p class="note">{_e(rate)}No readable agreement.json in this results folder: the ROC AUC of each '
                    "analytic score is not available for this run.</p>")
        return body
    b = a.get("bootstrap") or {}
    body.append(f'<p class="note">{_e(rate)}Every valid executed grasp of the run is hold-tested in MuJoCo (loads k·m·g '
                "along ±x, ±y, ±z; docs/physics.md): " + _e(f"{_t(a.get('used'))} grasps with a simulation that ran "
                f"({_t(a.get('held'))} held; {_t(a.get('diverged'))} diverged, left out) of {_t(a.get('samples'))} "
                f"samples, hand {_t(a.get('hand'))}, headline protocol {_t(a.get('headline_protocol'))}. ROC AUC: the "
                "probability that a held grasp scores above a dropped one (ties ½; 0.5 = chance), with its "
                f"{_t(b.get('interval'))} bootstrap interval over {_t(b.get('n_boot'))} resamples "
                f"(seed {_t(b.get('seed'))}).") + "</p>")
    body.append('<table class="sortable" id="agreement"><thead><tr><th>analytic score</th><th>ROC AUC</th>'
                "<th>95% CI</th><th>grasps</th><th>held</th></tr></thead><tbody>")
    for r in a.get("predictors") or []:
        if not isinstance(r, dict):
            continue
        ci = r.get("ci")
        lo, hi = (_num(ci[0]), _num(ci[1])) if isinstance(ci, list) and len(ci) == 2 else (None, None)
        ci_txt = MISSING if lo is None or hi is None else f"[{lo:.3f}–{hi:.3f}]"
        body.append(f'<tr><td class="l">{_e(r.get("label") or r.get("predictor"))}</td>' + _td(r.get("auc"), "score")
                    + f'<td data-v="{"" if lo is None else repr(lo)}">{ci_txt}</td>' + _td(r.get("n"), "count")
                    + _td(r.get("held"), "count") + "</tr>")
    body.append("</tbody></table>")
    if not a.get("predictors"):
        body.append('<p class="note">No grasp of this run was hold-tested with a simulation that ran: no AUC.</p>')
    c = a.get("confusion_force_closure_vs_hold")
    if isinstance(c, dict):
        body.append('<p class="note">Nominal force closure (headline protocol) against the hold test, in grasps:</p>'
                    '<table id="confusion"><thead><tr><th></th><th>held</th><th>dropped</th></tr></thead><tbody>'
                    '<tr><td class="l">force closure</td>' + _td(c.get("fc_held"), "count")
                    + _td(c.get("fc_dropped"), "count") + '</tr><tr><td class="l">no force closure</td>'
                    + _td(c.get("no_fc_held"), "count") + _td(c.get("no_fc_dropped"), "count") + "</tr></tbody></table>")
    if "roc" in images:
        body.append(f'<img class="plot" src="{_e(images["roc"])}" alt="ROC curves of the analytic scores against '
                    f'the hold test, {_e(run.slug)}">')
    elif a.get("predictors"):
        body.append('<p class="note">No ROC curves: this agreement.json holds no curve points (written before they '
                    "were recorded); the next run of this task and method writes them.</p>")
    return body


def _other_protocols(run: Run) -> list[str]:
    return [p for p in PROTOCOL_ORDER if p not in run.protocols] or ["none"]


def _folders_table(items: list[Broken], table_id: str, cls: str) -> str:
    return (f'<table id="{table_id}"><thead><tr><th>folder</th><th>reason</th></tr></thead><tbody>'
            + "".join(f'<tr class="{cls}"><td class="l"><code>results/{_e(b.folder)}</code></td>'
                      f'<td class="l wrap">{_e(b.reason)}</td></tr>' for b in items) + "</tbody></table>")


def _index(runs: list[Run], broken: list[Broken], curve_images: dict[str, str], notes: list[str]) -> str:
    body = ['<p class="note">Schmidt et al. (ICRA 2018), Table I, reproduced in MuJoCo: every result folder under '
            "<code>results/</code>, means over the evaluation objects. The highlighted row is the paper’s (the mean "
            "of its Table I), beside the paper’s tasks. Click a column header to sort; click a method for its "
            "per-object page. Rebuilt by <code>python -m graspbench report</code>.</p>",
            '<h2 id="leaderboard-h">Leaderboard</h2>', _leaderboard(runs)]
    body.append('<h2 id="protocols">Protocol comparison</h2><p class="note">Average Force Closure under each quality '
                "protocol and both denominators — displaced copies that start in collision counted as failures or "
                "left out — and each protocol’s quality (Simox’s for simox, the Ferrari–Canny ε for classical and "
                "soft), all on the same executed grasps of a run; “headline protocol”: the one of the run’s "
                "leaderboard row. For runs older than the protocol set the left-out denominator is derived from "
                "samples.csv. A protocol a run did not score is “not recorded in this run”: nothing here is "
                "estimated. " + _e(FC_FOOTNOTE) + "</p>")
    body.append(_protocols(runs))
    body.append('<h2 id="curves">Robustness curves</h2>')
    if curve_images:
        body.append('<p class="note">The force-closure rate of already-evaluated valid grasps as the pose error '
                    "bounds (±10 mm / ±5° at 1×) are scaled; a reduced, seeded experiment whose size is on each plot "
                    "and method page.</p>")
        for task, img in sorted(curve_images.items()):
            body.append(f'<h3>{_e(task)}</h3><img class="plot" src="{_e(img)}" alt="robustness curves of {_e(task)}">')
    else:
        body.append('<p class="note">No robustness_curve.json in any result folder yet: <code>python -m graspbench '
                    "robustness-curve --task TASK --method METHOD</code>.</p>")
    body += [f'<p class="broken">{_e(n)}</p>' for n in notes]
    incomplete = [b for b in broken if b.kind == "incomplete"]
    broken = [b for b in broken if b.kind != "incomplete"]
    if incomplete:
        body.append('<h2 id="incomplete">Incomplete runs</h2><p class="note">Result folders without a table1.json '
                    "yet, where a run has started (interrupted, or still running): not on the leaderboard until "
                    "the run finishes.</p>" + _folders_table(incomplete, "incomplete-table", "incomplete"))
    body.append('<h2 id="broken">Result folders that could not be read</h2>')
    if broken:
        body.append(_folders_table(broken, "broken-table", "broken"))
    else:
        body.append('<p class="note">Every result folder could be read.</p>')
    return _page("graspbench — leaderboard", "\n".join(body), 0)


# ---------------------------------------------------------------------- the site
class _Writer:
    """Writes a site file only when its bytes change (an unchanged file keeps its mtime); remembers every
    file of the build (`files`) and the ones written (`written`)."""

    def __init__(self):
        self.files: list[Path] = []
        self.written: list[Path] = []

    def text(self, path: Path, text: str) -> Path:
        return self.data(path, text.encode("utf-8"))

    def data(self, path: Path, data: bytes) -> Path:
        from graspbench.io import atomic_write_bytes

        path = Path(path)
        if not (path.is_file() and path.read_bytes() == data):
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(path, data)
            self.written.append(path)
        self.files.append(path)
        return path


def _remove_stale(out: Path, keep: set[Path]) -> None:
    """Delete what an earlier build wrote that this one did not: files under runs/, curves-*.png, and
    the folders left empty (screenshots/ and anything else is left alone)."""
    keep = {p.resolve() for p in keep}
    runs = out / "runs"
    if runs.is_dir():
        for p in sorted(runs.rglob("*"), key=lambda p: len(p.parts), reverse=True):
            if p.is_file() and p.resolve() not in keep:
                p.unlink()
            elif p.is_dir() and not any(p.iterdir()):
                p.rmdir()
    for p in out.glob("curves-*.png"):
        if p.resolve() not in keep:
            p.unlink()


def build_site(results_root: Path | None = None, out: Path | None = None) -> SiteResult:
    """Write the site for `results_root` (default: the results folder) into `out` (default:
    `<results_root>/site`), replacing what a previous build wrote there (screenshots/ is kept).

    Incremental: a file is written only when its bytes change, and a picture is drawn only when the key
    of its inputs differs from the one recorded in `out/pictures.json` (`graspbench.site_plots`);
    what an earlier build wrote for a run that is gone is deleted."""
    from graspbench.paths import results_dir

    root = Path(results_root) if results_root is not None else results_dir()
    out = Path(out) if out is not None else root / "site"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SiteError(f"cannot write the site into {out}: {exc}") from exc
    runs, broken = collect_runs(root)
    w = _Writer()
    cache = PictureCache(out)
    w.text(out / "style.css", CSS)
    w.text(out / "sort.js", SORT_JS)
    for run in runs:
        d = out / "runs" / run.slug
        images: dict[str, Any] = {"files": []}
        rel = f"{run.slug}/"
        try:
            title = (f"{run.task}, {run.hand}, {run.method}: per object "
                     f"({_t(run.meta.get('samples_per_object'))} samples each)")
            w.files.append(cache.picture(f"runs/{rel}bars.png", "bars",
                                         bars_inputs(run.table, title=title, with_paper=run.beside_paper), draw_bars))
            images["bars"] = rel + "bars.png"
        except Exception as exc:  # a picture must never cost the page
            run.problems.append(f"bar charts not drawn: {type(exc).__name__}: {exc}")
        src = run.folder / "examples.png"
        if src.is_file():
            try:
                w.files.append(cache.picture(f"runs/{rel}examples.jpg", "examples", examples_inputs(src),
                                             draw_examples(src)))
                images["examples"] = rel + "examples.jpg"
            except Exception as exc:
                run.problems.append(f"examples.png unreadable: {type(exc).__name__}: {exc}")
        if run.curve is not None:
            try:
                inputs = curves_inputs([run.curve], title=f"Robustness curve — {run.task}, {run.method}")
                w.files.append(cache.picture(f"runs/{rel}robustness_curve.png", "curves", inputs, draw_curves))
                images["curve"] = rel + "robustness_curve.png"
            except Exception as exc:
                run.problems.append(f"robustness curve not drawn: {type(exc).__name__}: {exc}")
        if run.agreement is not None:
            try:
                inputs = roc_inputs(run.agreement, title=f"Analytic scores vs the hold test — {run.task}, {run.hand}, "
                                                         f"{run.method}")
                if inputs is not None:
                    w.files.append(cache.picture(f"runs/{rel}roc.png", "roc", inputs, draw_roc))
                    images["roc"] = rel + "roc.png"
            except Exception as exc:
                run.problems.append(f"ROC curves not drawn: {type(exc).__name__}: {exc}")
        for name in COPIED_FILES:
            if (run.folder / name).is_file():
                w.data(d / name, (run.folder / name).read_bytes())
                images["files"].append(rel + name)
        w.text(out / run.page, _run_page(run, images))
    curve_images, notes = {}, []
    for task in sorted({r.task for r in runs if r.curve is not None}):
        curves = [r.curve for r in sorted(runs, key=lambda r: r.method) if r.task == task and r.curve is not None]
        try:
            name = f"curves-{task}.png"
            w.files.append(cache.picture(name, "curves", curves_inputs(curves, title=f"Robustness curves — {task}"),
                                         draw_curves))
            curve_images[task] = name
        except Exception as exc:
            notes.append(f"{task}: robustness curves not drawn: {type(exc).__name__}: {exc}")
    index = w.text(out / "index.html", _index(runs, broken, curve_images, notes))
    _remove_stale(out, set(w.files))
    manifest = out / "pictures.json"
    before = manifest.read_bytes() if manifest.is_file() else None
    w.files.append(cache.save())
    if manifest.read_bytes() != before:
        w.written.append(manifest)
    w.written += [out / r for r in cache.drawn]
    return SiteResult(index, runs, [b for b in broken if b.kind != "incomplete"], w.files,
                      incomplete=[b for b in broken if b.kind == "incomplete"], written=w.written,
                      drawn=list(cache.drawn), reused=list(cache.reused))
