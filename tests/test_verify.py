"""`python -m graspbench verify` (issue 22 point 15) and plain CSV files (point 10), on a small private
run: a 60 mm ball, the centroid method, 4 samples x 5 displaced copies (the smoke task's shape, smaller).

verify re-evaluates with the evaluation's own code, so on this machine it agrees exactly; a tampered
record must fail, a difference of the size the issue measured across CPUs must pass."""

import csv
import shutil

import pytest
from conftest import tiny_task, tiny_world

from graspbench.benchmark import evaluate
from graspbench.cli import main
from graspbench.tasks import load_task
from graspbench.verify import ATOL, COPY_TOL, RTOL, _within, read_samples_csv, verify_run

TASK = tiny_task({"samples_per_object": 4, "perturbations": 5, "chunk_size": 2, "bootstrap": 20})


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    mp, dirs = tiny_world(tmp_path_factory, TASK)
    tasks = dirs["tasks"]
    r = evaluate(load_task("tiny"), "centroid", workers=1)
    rows = read_samples_csv(r.folder / "samples.csv")
    assert len(rows) == 4 and any(x["status"] == "ok" for x in rows)
    yield {"folder": r.folder, "results": dirs["results"], "tasks": tasks}
    mp.undo()


def _tampered(run, tmp_path, edit) -> str:
    folder = tmp_path / "tampered"
    shutil.copytree(run["folder"], folder)
    rows = read_samples_csv(folder / "samples.csv")
    edit(rows)
    with open(folder / "samples.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    return str(folder)


def test_verify_agrees_with_its_own_run(run, capsys):
    assert main(["verify", str(run["folder"]), "--samples", "3", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "3 of 4 samples (seed 1)" in out and "agreement: within the tolerances" in out
    assert "(the run's)" in out  # same evaluation key: same code, task and method
    report = verify_run(run["folder"], samples=10)  # more than there are: all of them, and exactly equal
    assert len(report.checked) == 4 and report.differences == [] and report.ok
    assert report.compared["decision"] >= 4 * 4 and report.compared["value"] >= 4 * 4


def test_verify_fails_on_a_tampered_record(run, tmp_path, capsys):
    def flip(rows):
        ok = next(r for r in rows if r["status"] == "ok")
        ok["force_closure"] = "False" if ok["force_closure"] == "True" else "True"
        ok["quality"] = repr(float(ok["quality"] or 0) * 1.01 + 0.01)

    folder = _tampered(run, tmp_path, flip)
    assert main(["verify", folder, "--samples", "4"]) == 1
    out = capsys.readouterr().out
    assert "force_closure: recorded" in out and "OUTSIDE" in out and "agreement: NO" in out


def test_verify_passes_differences_of_the_size_measured_across_cpus(run, tmp_path, capsys):
    def nudge(rows):
        ok = next(r for r in rows if r["status"] == "ok")
        ok["quality"] = f"{float(ok['quality']) + 4.8e-5:.6g}"  # the largest cross-CPU quality difference seen
        ok["perturbation_collisions"] = str(int(ok["perturbation_collisions"]) + 1)  # one copy's collision

    folder = _tampered(run, tmp_path, nudge)
    assert main(["verify", folder, "--samples", "4"]) == 0
    out = capsys.readouterr().out
    assert "within tolerance" in out and "agreement: within the tolerances" in out


def test_tolerances_are_the_named_ones():
    row = {"perturbations": "300", "perturbation_collisions": "10"}
    assert _within("value", "0.192047", "0.192095", row)  # 4.8e-5
    assert not _within("value", "0.192047", "0.194047", row)  # 2e-3: a changed grasp
    assert _within("value", "0", f"{ATOL / 2:g}", row) and not _within("value", "0", f"{ATOL * 2:g}", row)
    assert _within("value", "100", f"{100 * (1 + RTOL / 2):g}", row)
    assert _within("copies", "21", str(21 + COPY_TOL), row) and not _within("copies", "21", str(22 + COPY_TOL), row)
    assert _within("fraction", "0.5", f"{0.5 + 1 / 290:.6g}", row) and not _within("fraction", "0.5", "0.52", row)
    assert not _within("decision", "True", "False", row) and not _within("count", "5", "6", row)


def test_verify_names_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert main(["verify", str(tmp_path)]) == 2
    assert "table1.json" in capsys.readouterr().err


def test_every_csv_the_package_writes_is_plain(run, tmp_path):
    """samples.csv, table1.csv, leaderboard.csv of the run, and the training metrics CSVs: no "#" line,
    the header first, csv.DictReader reads the columns."""
    from graspbench.model.train import EPOCH_FIELDS, STEP_FIELDS, _Metrics

    m = _Metrics(tmp_path, None)
    m.add_steps([{f: 1 if f == "step" else 0.5 for f in STEP_FIELDS}])
    m.add_epoch({f: 1 if f == "epoch" else 0.25 for f in EPOCH_FIELDS})
    m.close()
    files = {run["folder"] / "samples.csv": "object", run["folder"] / "table1.csv": "object",
             run["results"] / "leaderboard.csv": "task", tmp_path / "metrics_steps.csv": STEP_FIELDS[0],
             tmp_path / "metrics_epochs.csv": EPOCH_FIELDS[0]}
    for path, first in files.items():
        lines = path.read_text().splitlines()
        assert not any(ln.startswith("#") for ln in lines), path
        assert lines[0].split(",")[0] == first, path
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
        assert rows and list(rows[0])[0] == first and None not in rows[0], path
