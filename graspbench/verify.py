"""Re-evaluate a recorded run and say whether it reproduces (`python -m graspbench verify`).

`verify_run(folder, samples=N, seed=S)` reads a results folder (`results/<task>/<method>/`:
table1.json for the task, method and evaluation key, samples.csv for the per-sample records), picks a
seeded random subset of its rows (`default_rng(seed)`, without replacement, then in (object, sample)
order), evaluates each again with the evaluation's own code (`graspbench.benchmark.evaluate_chunk`,
one sample per chunk: the same view stream `view_rng(seed, object, k)`, the same displaced copies
`robustness_seed(seed, object, k)`, the same method as recorded) and compares every column of
samples.csv under a named tolerance (`TOLERANCES`):

* decisions — status, valid, avpp_needed and every protocol's force_closure of the executed grasp:
  identical;
* counts — contacts, perturbations (displaced copies made), object_pixels: identical;
* copies — perturbation_collisions and every protocol's perturbation_force_closure: within
  `COPY_TOL` (1) displaced copy per sample, robustness fractions within what one copy changes;
* values — quality, epsilon, avpp_distance, z_shift, every protocol's quality: within
  `RTOL` = 1e-3 relative or `ATOL` = 1e-4 absolute.

Why these: on one machine and backend a run is bit-identical (the records of a re-run are equal,
`tests/test_backends.py`), so anything but exact agreement there is a real difference. Across CPUs the
closings and the quality's LP/qhull arithmetic round differently: a full `table1` DCNN run on an AMD
EPYC against the committed (Intel) records differed in 915 of 4,864 rows — Simox quality and ε in the
5th–6th significant digit (max 4.8e-5 absolute), 4 samples with one displaced copy's classical/soft
decision flipped, 1 sample with a collision count off by one; no executed grasp's decision and no
mean at the printed precision. The tolerances admit exactly that much (the quality's by a factor of
2 over the largest difference seen) and nothing of the size a changed method, view or hand makes.

Each sample is evaluated as a chunk of its own, so a method that predicts in batches (the DCNN's
`predict_batch`) sees a batch of one where the run saw its chunk (`chunk_size`); XLA on CPU may round
that differently (measured: 3 samples of the committed table1-quick DCNN run on the machine that made
it, one with ε and quality 1e-7 apart — in the 6th digit, well within `ATOL`).

samples.csv stores floats with 6 significant digits, so the re-evaluated records are written through
the same writer (`graspbench.benchmark.write_samples_csv`) and compared as read back.
"""

from __future__ import annotations

import csv
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from graspbench.errors import GraspbenchError

RTOL = 1e-3  # relative, on quality-like values (largest cross-CPU difference seen: 4.8e-5 absolute)
ATOL = 1e-4  # absolute, same values: ε and quality near 0
COPY_TOL = 1  # displaced copies per sample whose decision or collision may differ across CPUs

DECISIONS = ("status", "valid", "avpp_needed", "force_closure")
COUNTS = ("contacts", "perturbations", "object_pixels")
COPY_COUNTS = ("perturbation_collisions",)
FRACTIONS = ("robustness", "robustness_valid")
VALUES = ("quality", "epsilon", "avpp_distance", "z_shift")
#: per protocol P, the columns "P:<name>" by kind
PROTOCOL_KINDS = {"force_closure": "decision", "perturbation_force_closure": "copies", "robustness": "fraction",
                  "robustness_valid": "fraction", "quality": "value"}
NOT_COMPARED = ("object", "sample_index", "seconds", "reason")  # keys, compute time, a message

TOLERANCES = {
    "decision": "identical",
    "count": "identical",
    "copies": f"within {COPY_TOL} displaced copy",
    "fraction": f"within what {COPY_TOL} displaced copy changes (1/copies)",
    "value": f"within rtol {RTOL:g} or atol {ATOL:g}",
}


class VerifyError(GraspbenchError):
    """A results folder cannot be verified (missing or unreadable files, a task that changed)."""


@dataclass
class Difference:
    object: str
    sample_index: int
    column: str
    kind: str
    recorded: str
    now: str
    within: bool  # within the kind's tolerance (an exact difference of a "value" may still be within)


@dataclass
class VerifyReport:
    folder: Path
    task: str
    method: str
    rows_total: int
    checked: list[tuple[str, int]]
    differences: list[Difference]
    compared: dict[str, int]  # kind -> cells compared
    recorded_key: str | None
    current_key: str
    seed: int
    notes: list[str] = field(default_factory=list)

    @property
    def outside(self) -> list[Difference]:
        return [d for d in self.differences if not d.within]

    @property
    def ok(self) -> bool:
        return bool(self.checked) and not self.outside

    def summary(self) -> str:
        """A readable account: what was checked, per kind how many cells differ and how far, the verdict."""
        key_note = ("the run's" if self.recorded_key == self.current_key else
                    f"differs from the run's {self.recorded_key}: code, task, hand, objects or method changed since")
        lines = [f"verify {self.folder}: {len(self.checked)} of {self.rows_total} samples (seed {self.seed}), "
                 f"task {self.task}, method {self.method}",
                 f"  evaluation key {self.current_key} ({key_note})"]
        for kind, tol in TOLERANCES.items():
            n = self.compared.get(kind, 0)
            if not n:
                continue
            diff = [d for d in self.differences if d.kind == kind]
            out = [d for d in diff if not d.within]
            worst = ""
            if kind in ("value", "fraction") and diff:
                worst = f", largest |difference| {max(_abs_diff(d) for d in diff):.3g}"
            label = {"copies": "copies"}.get(kind, kind + "s")
            lines.append(f"  {label:10s} ({tol}): {n} cells, {len(diff)} differ, {len(out)} outside{worst}")
        for d in self.differences[:20]:
            lines.append(f"    {d.object} #{d.sample_index} {d.column}: recorded {d.recorded or '(empty)'}, now "
                         f"{d.now or '(empty)'} ({d.kind}, {'within' if d.within else 'OUTSIDE'} tolerance)")
        if len(self.differences) > 20:
            lines.append(f"    … {len(self.differences) - 20} more")
        lines += [f"  note: {n}" for n in self.notes]
        lines.append("agreement: within the tolerances" if self.ok else
                     "agreement: NO — " + (f"{len(self.outside)} cell(s) outside the tolerances" if self.checked
                                           else "no sample was checked"))
        return "\n".join(lines)


def _abs_diff(d: Difference) -> float:
    try:
        return abs(float(d.recorded) - float(d.now))
    except ValueError:
        return math.inf


def read_samples_csv(path: Path) -> list[dict[str, str]]:
    """The rows of a samples.csv (plain CSV, header first). Raises VerifyError naming the file."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise VerifyError(f"{path}: cannot read the run's samples ({exc})") from exc
    if rows and ("object" not in rows[0] or "sample_index" not in rows[0]):
        raise VerifyError(f"{path}: not a samples.csv (its header has no object/sample_index column)")
    return rows


def _kind(column: str) -> str | None:
    if column in NOT_COMPARED:
        return None
    if ":" in column:
        return PROTOCOL_KINDS.get(column.split(":", 1)[1])
    for kind, cols in (("decision", DECISIONS), ("count", COUNTS), ("copies", COPY_COUNTS), ("fraction", FRACTIONS),
                       ("value", VALUES)):
        if column in cols:
            return kind
    return "decision"  # a column this module does not know: compared exactly


def _within(kind: str, a: str, b: str, row_now: dict[str, str]) -> bool:
    if a == b:
        return True
    if kind in ("decision", "count"):
        return False
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    if kind == "copies":
        return abs(x - y) <= COPY_TOL
    if kind == "fraction":  # fc copies / copies (or / copies without a collision): one copy moves it by 1/n
        try:
            n = int(float(row_now.get("perturbations") or 0)) - int(float(row_now.get("perturbation_collisions") or 0))
        except ValueError:
            n = 0
        return abs(x - y) <= COPY_TOL / max(1, n - COPY_TOL) + 1e-5  # + the 6-digit printing
    return math.isclose(x, y, rel_tol=RTOL, abs_tol=ATOL)


def _load(folder: Path):
    from graspbench.tasks import load_task

    tpath = folder / "table1.json"
    try:
        meta = json.loads(tpath.read_text())["meta"]
    except FileNotFoundError as exc:
        raise VerifyError(f"{tpath}: no table1.json here; verify takes a run's results folder, "
                          "results/<task>/<method>/") from exc
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise VerifyError(f"{tpath}: unreadable run record ({type(exc).__name__}: {exc})") from exc
    for k in ("task", "method", "task_hash"):
        if k not in meta:
            raise VerifyError(f"{tpath}: its meta has no {k!r}; re-run it with this graspbench")
    task = load_task(meta["task"])
    if task.hash != meta["task_hash"]:
        raise VerifyError(f"{tpath}: recorded with task {meta['task']!r} of hash {meta['task_hash'][:12]}, its file "
                          f"({task.path}) now hashes {task.hash[:12]}: the task changed since the run, so its records "
                          "cannot be reproduced from it")
    return meta, task


def verify_run(folder: str | Path, *, samples: int = 20, seed: int = 0) -> VerifyReport:
    """Re-evaluate `samples` seeded random rows of the run in `folder` and compare (module docstring)."""
    from graspbench import benchmark
    from graspbench.methods.registry import load_method
    from graspbench.render import select_backend

    folder = Path(folder)
    meta, task = _load(folder)
    rows = read_samples_csv(folder / "samples.csv")
    if samples < 1:
        raise VerifyError(f"--samples must be at least 1, got {samples}")
    spec = meta["method"]
    method = load_method(spec, task)
    objects = list(task.config["objects"]["eval"])
    fp = benchmark.method_fingerprint(method, objects)
    key = benchmark.evaluation_key(task, spec, fp, benchmark.code_version(method))
    notes = []
    if meta.get("method_fingerprint") not in (None, fp):
        notes.append(f"the method's fingerprint is {fp}, the run recorded {meta['method_fingerprint']} "
                     "(its parameters, description or inputs changed)")
    rng = np.random.default_rng(int(seed))
    pick = sorted(rng.choice(len(rows), size=min(int(samples), len(rows)), replace=False).tolist()) if rows else []
    chosen = sorted((rows[i] for i in pick), key=lambda r: (r["object"], int(r["sample_index"])))
    protocols = tuple(c.split(":", 1)[0] for c in (rows[0] if rows else {}) if ":" in c)
    protocols = tuple(dict.fromkeys(protocols))
    select_backend()
    records = []
    benchmark._WORKER["context"] = None
    try:
        for r in chosen:
            o, k = r["object"], int(r["sample_index"])
            job = {"run_key": key, "task_path": str(task.path), "task_name": task.name, "task_config": task.config,
                   "method": spec, "method_object": method, "object": o, "start": k, "stop": k + 1}
            records += benchmark.evaluate_chunk(job)["records"]
    finally:
        benchmark._close_objects()
        benchmark._WORKER["context"] = None
    with tempfile.TemporaryDirectory() as tmp:  # the run's own writer: the same 6-digit cells
        now_rows = read_samples_csv(benchmark.write_samples_csv(Path(tmp) / "samples.csv", records, protocols))
    compared: dict[str, int] = {}
    differences = []
    for rec, now in zip(chosen, now_rows):
        for col, a in rec.items():
            kind = _kind(col)
            if kind is None:
                continue
            b = now.get(col, "")
            compared[kind] = compared.get(kind, 0) + 1
            if a != b:
                differences.append(Difference(rec["object"], int(rec["sample_index"]), col, kind, a, b,
                                              _within(kind, a, b, now)))
    return VerifyReport(folder, task.name, spec, len(rows), [(r["object"], int(r["sample_index"])) for r in chosen],
                        differences, compared, meta.get("evaluation_key"), key, int(seed), notes)
