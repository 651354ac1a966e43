"""The hold test inside a run (graspbench.benchmark): every valid executed grasp is hold-tested and its
fields recorded, Table I gets the Holds column and the run its agreement files, `[evaluation.hold]`
is part of the evaluation key, and `enabled = false` turns it all off. A private task on one
procedural ball, the centroid baseline (no grasp database), real rendering and MuJoCo."""

import json

import pytest

from conftest import make_private_assets, private_environment
from graspbench.benchmark import EvaluationConfig, EvaluationError, evaluate, evaluation_key, work_dir
from graspbench.methods import load_method, method_slug
from graspbench.tasks import load_task

TASK = """name = "holdy"
hand = "armar3_right"

[objects]
train = ["ball"]
eval = ["ball"]

[planner]
grasps = 8

[evaluation]
samples_per_object = 3
perturbations = 2
chunk_size = 3
bootstrap = 50
"""


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("assets")
    make_private_assets(root, {"ball": ("sphere", "radius = 0.03")})
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "holdy.toml").write_text(TASK)
    mp = pytest.MonkeyPatch()
    private_environment(mp, tmp_path_factory, assets=root, tasks=tasks, data=tmp_path_factory.mktemp("data"),
                        results=tmp_path_factory.mktemp("results"))
    yield
    mp.undo()


def _records(task):
    folder = work_dir(task.name, method_slug("centroid")) / "chunks"
    return [r for f in sorted(folder.glob("*.json")) for r in json.loads(f.read_text())["records"]]


def test_a_run_records_the_hold_test_of_every_valid_grasp():
    task = load_task("holdy")
    res = evaluate(task, "centroid", workers=1)
    recs = _records(task)
    assert len(recs) == 3
    for r in recs:
        assert r["hold_tested"] == (r["status"] == "ok" and r["valid"])
        if r["hold_tested"]:
            assert isinstance(r["held"], bool) and r["hold_failure"] == ""
            assert r["hold_position"] >= 0 and r["hold_angle"] >= 0 and r["hold_penetration"] <= 1e-3
            assert r["held"] == (r["hold_direction"] is None)
        else:
            assert r["held"] is False
    assert any(r["hold_tested"] for r in recs)
    mean = res.table["mean"]
    assert mean["hold"] == pytest.approx(sum(r["held"] for r in recs) / 3)
    assert "| Nominal FC | Holds |" in (res.folder / "table1.md").read_text()
    assert "hold_lo" in (res.folder / "table1.csv").read_text()
    assert "held,hold_tested" in (res.folder / "samples.csv").read_text()
    agreement = json.loads((res.folder / "agreement.json").read_text())
    assert agreement["hand"] == "armar3_right" and agreement["used"] == sum(r["hold_tested"] for r in recs)
    assert (res.folder / "agreement.md").is_file()
    prov = json.loads((res.folder / "provenance.json").read_text())
    assert prov["hold"]["steps"] == 100 and prov["hold"]["gains"]["source"] == "defaults"


def test_hold_constants_are_in_the_evaluation_key_and_the_test_can_be_off(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    task = load_task("holdy")
    method = load_method("centroid", task)
    key = evaluation_key(task, "centroid", "fp", "code")
    assert evaluation_key(task.with_overrides(evaluation={"hold": {"steps": 99}}), "centroid", "fp", "code") != key
    off = task.with_overrides(evaluation={"hold": {"enabled": False}})
    assert evaluation_key(off, "centroid", "fp", "code") != key
    res = evaluate(off, "centroid", workers=1, method=method)
    assert not any(r["hold_tested"] or r["held"] for r in _records(off))
    assert not (res.folder / "agreement.json").exists()
    md = (res.folder / "table1.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| **mean**"))
    assert "| **–** |" in row  # the Holds cell of a run without the test


def test_a_bad_hold_section_is_an_evaluation_error_naming_the_key():
    with pytest.raises(EvaluationError, match="hold: unknown key"):
        EvaluationConfig.from_section({"hold": {"stepz": 3}})
    with pytest.raises(EvaluationError, match="hold steps"):
        EvaluationConfig.from_section({"hold": {"steps": 0}})
    assert EvaluationConfig.from_section({"hold": {"steps": 7}}).to_dict()["hold"]["steps"] == 7
