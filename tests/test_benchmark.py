"""The Table I evaluation protocol (graspbench.benchmark): failures, invalid grasps, resumption, the
results lock, baselines and the method registry. Real rendering, MuJoCo and planning, no mocks.

Everything runs on a private asset folder with one procedural object (a 60 mm ball) and a private
task (`tiny`: 200×200 camera as Table I, 8 planned grasps, a few samples and perturbations), with
data and results in temporary folders.
"""

import json
import re
import textwrap

import numpy as np
import pytest
from conftest import tiny_task, tiny_world

from graspbench.benchmark import EvaluationError, evaluate, results_folder, run_identity, work_dir
from graspbench.dataset import ObjectGeometry
from graspbench.io import folder_lock
from graspbench.methods import GraspMethod, GroundTruthMethod, load_method, method_slug
from graspbench.methods.baselines import RandomMethod
from graspbench.methods.registry import MethodError
from graspbench.tasks import load_task, planner_config
from graspbench.transforms import make_pose


TASK = tiny_task({"samples_per_object": 2, "perturbations": 5, "chunk_size": 1, "bootstrap": 50},
                 planner={"seed": 0, "grasps": 8})


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    """Private assets, task, cache, data (with the ball's grasp database) and results for the module."""
    from graspbench.planner import plan_objects

    mp, dirs = tiny_world(tmp_path_factory, TASK)
    data = dirs["data"]
    tasks = dirs["tasks"]
    task = load_task("tiny")
    plan_objects(["ball"], hand=task.config["hand"], config=planner_config(task.config["planner"]),
                 seed=task.config["planner"]["seed"], workers=1)
    yield {"data": data, "tasks": tasks}
    mp.undo()


@pytest.fixture
def task():
    return load_task("tiny")


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """Empty data and results folders for one test (no grasp databases)."""
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    return tmp_path


def records(task, spec) -> list[dict]:
    """Every record in the chunk files of a run, in (object, sample) order."""
    folder = work_dir(run_identity(task).name, method_slug(spec)) / "chunks"  # task~hash for an override
    out = [r for f in sorted(folder.glob("*.json")) for r in json.loads(f.read_text())["records"]]
    return sorted(out, key=lambda r: (r["object"], r["sample_index"]))


def _check_ranges(recs):
    for r in recs:
        assert 0.0 <= r["robustness"] <= 1.0
        assert r["quality"] >= 0.0 and r["epsilon"] >= 0.0
        assert r["perturbation_collisions"] >= 0
        if r["valid"]:
            assert r["status"] == "ok"
            assert isinstance(r["contacts"], int) and r["contacts"] >= 0
        else:
            assert r["force_closure"] is False and r["robustness"] == 0.0 and r["quality"] == 0.0


# ---------------------------------------------------------------------- methods used here
class Raising(GraspMethod):
    name = "raising"

    def predict(self, depth, camera=None):
        raise RuntimeError("boom from the method")


class ReturnsNaN(GraspMethod):
    name = "nan"

    def predict(self, depth, camera=None):
        return np.full((4, 4), np.nan)


class ReturnsScaled(GraspMethod):
    name = "scaled"
    z_compensation = False

    def predict(self, depth, camera=None):
        T = make_pose(np.eye(3), [0.0, 0.0, 0.4])
        T[:3, :3] *= 2.0
        return T


def centre_in_camera(object_name, T_cam_obj) -> np.ndarray:
    return (np.asarray(T_cam_obj) @ np.r_[ObjectGeometry.load(object_name).centre, 1.0])[:3]


class InsideObject(GroundTruthMethod):
    """The GCP at the object's centre, approaching along the optical axis: the palm is inside the ball,
    between the GCP and the camera (so the visible surface's depth pixels are in the palm's way)."""

    name = "inside"

    def predict_with_truth(self, depth, camera, object_name, T_cam_obj):
        return make_pose(np.eye(3), centre_in_camera(object_name, T_cam_obj))


class BatchRaises(GraspMethod):
    """predict works (the oracle-free centroid grasp); predict_batch raises."""

    name = "batch-raises"
    z_compensation = False

    def predict(self, depth, camera=None):
        from graspbench.methods.baselines import CentroidMethod

        return CentroidMethod().predict(depth, camera)

    def predict_batch(self, depths, cameras=None):
        raise ValueError("batch boom")


# ---------------------------------------------------------------------- failures
@pytest.mark.parametrize("method, why", [
    (Raising(), "the method raised RuntimeError: boom from the method"),
    (ReturnsNaN(), "NaN or infinite"),
    (ReturnsScaled(), "not a rotation matrix"),
])
def test_a_failing_method_is_recorded_per_sample_and_the_run_completes(task, fresh, method, why):
    res = evaluate(task, method.name, workers=1, method=method)
    recs = records(task, method.name)
    assert len(recs) == 2 and [r["sample_index"] for r in recs] == [0, 1]
    for r in recs:
        assert r["status"] == "failed"
        assert why in r["reason"]
        assert r["valid"] is False and r["force_closure"] is False and r["robustness"] == 0.0
        assert r["T_cam_gcp"] is None
        assert r["object_pixels"] > 0  # the view was rendered even though the method failed
    assert res.new_samples == 2
    rows = res.table["objects"]
    assert [row["object"] for row in rows] == ["ball"]
    assert rows[0]["failures"] == 2 and res.table["mean"]["failures"] == 2
    for row in (*rows, res.table["mean"]):
        assert row["force_closure"] == 0.0 and row["nominal_force_closure"] == 0.0 and row["valid"] == 0.0
    assert (res.folder / "samples.csv").is_file()
    assert why.split(":")[0] in (res.folder / "samples.csv").read_text()


def test_a_hand_inside_the_object_without_avpp_is_invalid_everywhere(task, fresh):
    t = task.with_overrides(evaluation={"samples_per_object": 3}, execution={"avpp": False})
    res = evaluate(t, "inside", workers=1, method=InsideObject())
    recs = records(t, "inside")
    assert len(recs) == 3
    for r in recs:
        assert r["status"] == "ok"
        assert r["valid"] is False and r["robustness"] == 0.0 and r["force_closure"] is False
        assert r["avpp_needed"] is False and r["avpp_distance"] == 0.0  # AVPP was off
        assert "collides with the object" in r["reason"] and r["colliding_links"]
        # the grasp executed is the method's: the object's centre
        np.testing.assert_allclose(np.asarray(r["T_cam_gcp"])[:3, 3], centre_in_camera("ball", r["T_cam_obj"]),
                                   atol=1e-9)
        assert r["T_cam_gcp"] == r["T_cam_pred"]
    _check_ranges(recs)
    assert res.table["mean"]["valid"] == 0.0 and res.table["mean"]["force_closure"] == 0.0


def test_avpp_moves_the_same_grasps_out_of_the_object(task, fresh):
    t = task.with_overrides(evaluation={"samples_per_object": 2, "perturbations": 0})
    evaluate(t, "inside", workers=1, method=InsideObject(), write_results=False)
    recs = records(t, "inside")
    assert len(recs) == 2
    for r in recs:
        assert r["status"] == "ok" and r["avpp_needed"] is True and r["avpp_freed"] is True
        assert r["avpp_distance"] > 0.0
        moved = np.asarray(r["T_cam_gcp"])[:3, 3] - np.asarray(r["T_cam_pred"])[:3, 3]
        np.testing.assert_allclose(moved, [0.0, 0.0, -r["avpp_distance"]], atol=1e-9)  # back along −approach
        # perturbations = 0: the robustness is the nominal grasp's force closure
        assert r["robustness"] == float(r["force_closure"])
    _check_ranges(recs)


# ---------------------------------------------------------------------- scores, resumption
def test_baseline_records_are_in_range(task, fresh):
    t = task.with_overrides(evaluation={"samples_per_object": 3})
    res = evaluate(t, "centroid", workers=1)
    recs = records(t, "centroid")
    assert len(recs) == 3 and all(r["status"] == "ok" for r in recs)
    assert any(r["valid"] for r in recs)
    _check_ranges(recs)
    for r in recs:
        assert r["z_shift"] == 0.0  # the centroid reads the camera: no Z-compensation
    for row in (*res.table["objects"], res.table["mean"]):
        for k in ("valid", "force_closure", "avpp", "nominal_force_closure"):
            assert 0.0 <= row[k] <= 1.0
            lo, hi = row[f"{k}_ci"]
            assert 0.0 <= lo <= row[k] <= hi <= 1.0
    assert res.table["objects"][0]["valid"] == pytest.approx(np.mean([r["valid"] for r in recs]))
    assert res.table["objects"][0]["force_closure"] == pytest.approx(np.mean([r["robustness"] for r in recs]))


KEYS = ("object", "sample_index", "status", "reason", "valid", "force_closure", "robustness", "quality",
        "epsilon", "contacts", "avpp_needed", "avpp_distance", "T_cam_obj", "T_cam_pred", "T_cam_gcp")


def test_an_interrupted_run_resumes_to_the_same_records(task, tmp_path, monkeypatch):
    t = task.with_overrides(evaluation={"samples_per_object": 3})
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "a" / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "a" / "results"))
    part = evaluate(t, "random", workers=1, max_chunks=1, write_results=False)
    assert part.new_samples == 1 and part.table == {}
    assert len(list((work_dir(run_identity(t).name, "random") / "chunks").glob("*.json"))) == 1
    rest = evaluate(t, "random", workers=1, write_results=False)
    assert rest.kept_samples == 1 and rest.new_samples == 2
    resumed = records(t, "random")
    again = evaluate(t, "random", workers=1, write_results=False)  # nothing left to do
    assert again.new_samples == 0 and again.kept_samples == 3

    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "b" / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "b" / "results"))
    whole = evaluate(t, "random", workers=1, write_results=False)
    assert whole.new_samples == 3
    straight = records(t, "random")
    assert len(resumed) == len(straight) == 3
    assert [{k: r[k] for k in KEYS} for r in resumed] == [{k: r[k] for k in KEYS} for r in straight]
    # the three samples are different views
    assert len({json.dumps(r["T_cam_obj"]) for r in straight}) == 3


@pytest.mark.parametrize("changed", ["quality/closure.py", "sim/closing.py", "execution.py", "methods/baselines.py"])
def test_a_chunk_computed_by_other_code_is_recomputed(task, fresh, monkeypatch, changed):
    """The evaluation key holds a hash over the closing/scoring code: editing one of those sources
    (here: its bytes as hashed, with a comment added) invalidates every chunk."""
    from graspbench import benchmark, paths

    t = task.with_overrides(evaluation={"samples_per_object": 1, "perturbations": 0})
    first = evaluate(t, "centroid", workers=1, write_results=False)
    again = evaluate(t, "centroid", workers=1, write_results=False)
    assert first.new_samples == 1 and again.new_samples == 0 and again.kept_samples == 1
    before = benchmark.code_version(load_method("centroid", t))
    target = (paths.REPO_ROOT / "graspbench" / changed).resolve()
    real = benchmark._read_source
    monkeypatch.setattr(benchmark, "_read_source", lambda p: real(p) + (b"\n# edited\n" if p.resolve() == target else b""))
    assert benchmark.code_version(load_method("centroid", t)) != before
    edited = evaluate(t, "centroid", workers=1, write_results=False)
    assert edited.new_samples == 1 and edited.kept_samples == 0


def test_the_code_version_ignores_code_that_does_not_compute_records(task, monkeypatch):
    from graspbench import benchmark, paths

    before = benchmark.code_version(load_method("centroid", task))
    real = benchmark._read_source
    report = (paths.REPO_ROOT / "graspbench" / "report.py").resolve()
    monkeypatch.setattr(benchmark, "_read_source", lambda p: real(p) + (b"# x" if p.resolve() == report else b""))
    assert benchmark.code_version(load_method("centroid", task)) == before


def test_a_chunk_of_another_configuration_is_recomputed(task, fresh):
    t = task.with_overrides(evaluation={"samples_per_object": 1, "perturbations": 0})
    evaluate(t, "centroid", workers=1, write_results=False)
    first = records(t, "centroid")[0]
    t2 = task.with_overrides(evaluation={"samples_per_object": 1, "perturbations": 3})
    res = evaluate(t2, "centroid", workers=1, write_results=False)
    assert res.new_samples == 1 and res.kept_samples == 0
    second = records(t2, "centroid")[0]
    assert second["T_cam_obj"] == first["T_cam_obj"]  # the view depends on (seed, object, k) only


def test_every_protocol_scores_the_same_closings_with_both_denominators(task, fresh):
    """Each record carries every protocol's nominal score and robustness under both denominators, from
    one set of closings: the same collision count for all, rates that are whole counts over it; the
    flat columns are the headline's; reordering the protocols changes the headline, not the numbers."""
    t = task.with_overrides(evaluation={"samples_per_object": 3})
    res = evaluate(t, "centroid", workers=1)
    recs = records(t, "centroid")
    assert res.table["protocols"] == ["simox", "classical", "soft"]
    assert [p["name"] for p in res.provenance["protocols"]] == ["simox", "classical", "soft"]
    assert res.provenance["protocols"][0]["n_perturbations"] == 5  # the count used, not the preset's 300
    scored = [r for r in recs if r["valid"] and r["perturbations"]]
    assert scored, "no valid grasp with perturbations: the test checks nothing"
    for r in recs:
        assert sorted(r["protocols"]) == ["classical", "simox", "soft"] and r["protocol"] == "simox"
        simox = r["protocols"]["simox"]
        assert (r["robustness"], r["robustness_valid"], r["force_closure"]) == (
            simox["robustness"], simox["robustness_valid"], simox["force_closure"])
        n, col = r["perturbations"], r["perturbation_collisions"]
        for name, v in r["protocols"].items():
            if not r["valid"]:
                assert v == {"force_closure": False, "quality": 0.0, "robustness": 0.0, "robustness_valid": 0.0,
                             "perturbation_force_closure": 0}, name
                continue
            k = v["perturbation_force_closure"]
            assert v["robustness"] == pytest.approx(k / n if n else 0.0), name
            assert v["robustness_valid"] == pytest.approx(k / (n - col) if n > col else 0.0), name
            assert v["robustness_valid"] >= v["robustness"]
        if r["valid"]:  # soft contacts add wrenches to the classical ones: never less force closure
            assert r["protocols"]["soft"]["perturbation_force_closure"] >= r["protocols"]["classical"][
                "perturbation_force_closure"]
    row = res.table["objects"][0]
    for name in ("simox", "classical", "soft"):
        got = row["protocols"][name]
        assert got["force_closure"] == pytest.approx(np.mean([r["protocols"][name]["robustness"] for r in recs]))
        assert got["force_closure_valid"] == pytest.approx(
            np.mean([r["protocols"][name]["robustness_valid"] for r in recs]))
    md = (res.folder / "table1.md").read_text()
    # a task that is not the paper's (table1, table1-quick with ARMAR-III) sets no paper footnote beside it
    assert "## Protocol `soft`" in md and "colliding copies" in md and "definition not given in the paper" not in md
    samples = (res.folder / "samples.csv").read_text().splitlines()[0].split(",")
    assert "soft:robustness_valid" in samples and "robustness_valid" in samples

    swapped = task.with_overrides(evaluation={"samples_per_object": 3, "protocols": ["soft", "simox"]})
    res2 = evaluate(swapped, "centroid", workers=1)
    assert res2.new_samples == 3  # another protocol set is another configuration: recomputed
    again = records(swapped, "centroid")
    for r, r0 in zip(again, recs):
        assert sorted(r["protocols"]) == ["simox", "soft"] and r["protocol"] == "soft"
        assert r["protocols"]["soft"] == r0["protocols"]["soft"] and r["protocols"]["simox"] == r0["protocols"]["simox"]
        assert r["robustness"] == r["protocols"]["soft"]["robustness"]  # the flat columns follow the headline
    assert res2.table["mean"]["force_closure"] == pytest.approx(res.table["mean"]["protocols"]["soft"]["force_closure"])


def test_protocol_names_are_checked_when_the_task_is_read(task, fresh, tmp_path):
    from graspbench.benchmark import EvaluationConfig
    from graspbench.tasks import TaskError

    bad = tmp_path / "badprot.toml"
    bad.write_text(TASK.replace('name = "tiny"', 'name = "badprot"') + 'protocols = ["simox", "hard"]\n')
    with pytest.raises(TaskError, match=re.escape(f"{bad} [evaluation] protocols: entry 2, 'hard', is not a quality "
                                                  "protocol; known: hand, classical, simox, soft")):
        load_task(bad)
    with pytest.raises(TaskError, match="listed twice"):
        task.with_overrides(evaluation={"protocols": ["soft", "soft"]})
    with pytest.raises(TaskError, match="must be a list of protocol names"):
        task.with_overrides(evaluation={"protocols": "simox"})
    with pytest.raises(EvaluationError, match=r"protocols = \['classical'\]"):  # the old key says what to write
        EvaluationConfig.from_section({"protocol": "classical"})


def test_a_locked_results_folder_is_an_error_naming_it(task, fresh):
    folder = results_folder("tiny", "centroid")
    with folder_lock(folder):
        with pytest.raises(EvaluationError, match=re.escape(str(folder))):
            evaluate(task, "centroid", workers=1)
    assert not (work_dir("tiny", "centroid") / "chunks").exists()  # nothing was evaluated
    # free again: the run goes through
    res = evaluate(task.with_overrides(evaluation={"samples_per_object": 1}), "centroid", workers=1,
                   write_results=False)
    assert res.new_samples == 1


# ---------------------------------------------------------------------- baselines
def test_the_oracle_beats_a_random_orientation(task):
    t = task.with_overrides(evaluation={"samples_per_object": 6})
    evaluate(t, "oracle", workers=1, write_results=False)
    evaluate(t, "random", workers=1, write_results=False)
    oracle, rnd = records(t, "oracle"), records(t, "random")
    assert len(oracle) == len(rnd) == 6
    assert [r["T_cam_obj"] for r in oracle] == [r["T_cam_obj"] for r in rnd]  # the same views
    _check_ranges(oracle + rnd)
    mo = np.mean([r["robustness"] for r in oracle])
    mr = np.mean([r["robustness"] for r in rnd])
    assert mo > mr, (mo, mr)
    assert mo >= 0.5
    assert sum(r["valid"] for r in oracle) > sum(r["valid"] for r in rnd)


def test_the_oracle_without_a_grasp_database_fails_each_sample_with_the_command(task, fresh):
    evaluate(task, "oracle", workers=1, write_results=False)
    recs = records(task, "oracle")
    assert len(recs) == 2
    for r in recs:
        assert r["status"] == "failed"
        assert "no grasp database" in r["reason"] and "graspbench plan" in r["reason"]


def test_random_method_is_deterministic_per_image():
    depth = np.zeros((50, 50), np.float32)
    depth[20:30, 20:30] = 0.4
    from graspbench.render import PinholeCamera

    cam = PinholeCamera(50, 50, 1.0)
    a, b = RandomMethod(seed=0).predict(depth, cam), RandomMethod(seed=0).predict(depth, cam)
    assert (a == b).all()
    assert not np.allclose(a[:3, :3], RandomMethod(seed=1).predict(depth, cam)[:3, :3])


# ---------------------------------------------------------------------- the registry
def test_unknown_methods_are_clear_errors(task):
    with pytest.raises(MethodError, match=r"unknown method 'nonexistent'.*dcnn, dcnn-mh, dcnn-score, oracle, centroid, random"):
        load_method("nonexistent", task)
    with pytest.raises(MethodError, match=r"cannot import module 'nomodule_graspbench_test'"):
        load_method("nomodule_graspbench_test:X", task)
    with pytest.raises(MethodError, match=r"module 'json' has no 'NoSuchClass'"):
        load_method("json:NoSuchClass", task)
    with pytest.raises(MethodError, match=r"is not a graspbench.methods.GraspMethod"):
        load_method("json:JSONDecoder", task)


def test_builtin_methods_load(task):
    assert load_method("centroid", task).name == "centroid"
    assert load_method("random", task).seed == 0
    oracle = load_method("oracle", task)
    assert oracle.hand == "armar3_right" and oracle.theta == task.config["dataset"]["theta"]
    assert method_slug("oracle") == "oracle"


def test_a_user_method_from_package_module_class(task, fresh, tmp_path, monkeypatch):
    pkg = tmp_path / "user_methods_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "mine.py").write_text(textwrap.dedent("""
        import numpy as np
        from graspbench.methods import CentroidMethod, GraspMethod

        class WithTask(CentroidMethod):
            def __init__(self, task):
                self.task = task

        class Plain(GraspMethod):
            z_compensation = False

            def predict(self, depth, camera=None):
                return CentroidMethod().predict(depth, camera)

        class Broken(GraspMethod):
            def __init__(self):
                raise ValueError("no weights here")

            def predict(self, depth, camera=None):
                pass
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    m = load_method("user_methods_pkg.mine:WithTask", task)
    assert isinstance(m, GraspMethod) and m.task is task
    plain = load_method("user_methods_pkg.mine:Plain", task)
    assert plain.name == "Plain"  # the class name when the class sets none
    with pytest.raises(MethodError, match="constructing Broken failed: no weights here"):
        load_method("user_methods_pkg.mine:Broken", task)
    spec = "user_methods_pkg.mine:Plain"
    assert method_slug(spec) == "user_methods_pkg.mine-Plain"
    # evaluated through the registry, the same numbers as the built-in it wraps
    t = task.with_overrides(evaluation={"samples_per_object": 1})
    evaluate(t, spec, workers=1, write_results=False)
    evaluate(t, "centroid", workers=1, write_results=False)
    mine, builtin = records(t, spec), records(t, "centroid")
    assert len(mine) == 1 and mine[0]["status"] == "ok"
    assert [{k: r[k] for k in KEYS} for r in mine] == [{k: r[k] for k in KEYS} for r in builtin]


def test_run_command_writes_every_result_file_and_a_leaderboard_row(task, fresh, capsys):
    from graspbench.cli import main
    from graspbench.paths import results_dir

    assert main(["run", "--task", "tiny", "--method", "centroid", "--workers", "1"]) == 0
    folder = results_folder("tiny", "centroid")
    for name in ("table1.md", "table1.csv", "table1.json", "samples.csv", "examples.png", "provenance.json"):
        assert (folder / name).is_file(), name
    prov = json.loads((folder / "provenance.json").read_text())
    assert prov["command"] == "python -m graspbench run --task tiny --method centroid"
    assert prov["samples_per_object"] == 2 and prov["perturbations"] == 5 and prov["task"] == "tiny"
    table = json.loads((folder / "table1.json").read_text())["table"]
    samples = (folder / "samples.csv").read_text().splitlines()
    assert len(samples) == 1 + 2 and samples[0].startswith("object,sample_index")
    assert [row["object"] for row in table["objects"]] == ["ball"]
    board = (results_dir() / "leaderboard.md").read_text()
    assert re.search(r"\| tiny \| armar3_right \| centroid \| simox \| 1 \| 2 \| 5 \|", board), board  # 1 object
    # a second run finds every chunk done and rewrites the same table
    assert main(["run", "--task", "tiny", "--method", "centroid", "--workers", "1"]) == 0
    assert json.loads((folder / "table1.json").read_text())["table"] == table
    # while another process holds the results folder, run stops with an error naming it
    with folder_lock(folder):
        assert main(["run", "--task", "tiny", "--method", "centroid", "--workers", "1"]) == 2
    assert str(folder) in capsys.readouterr().err


def test_report_redraws_a_runs_examples_from_its_chunks_and_names_a_run_without_them(task, fresh, capsys):
    from graspbench.benchmark import work_dir
    from graspbench.cli import main

    assert main(["run", "--task", "tiny", "--method", "random", "--workers", "1"]) == 0
    folder = results_folder("tiny", "random")
    drawn = (folder / "examples.png").read_bytes()
    (folder / "examples.png").unlink()
    assert main(["report", "--examples"]) == 0
    assert (folder / "examples.png").read_bytes() == drawn  # the same records, the same picture
    assert "tiny/random/examples.png: redrawn" in capsys.readouterr().out
    with folder_lock(folder):  # a run writing the folder: named, nothing drawn
        assert main(["report", "--examples"]) == 2
    assert str(folder) in capsys.readouterr().err
    for chunk in (work_dir("tiny", "random") / "chunks").glob("*.json"):
        chunk.unlink()
    assert main(["report", "--examples"]) == 2
    err = capsys.readouterr().err
    assert str(folder) in err and "evaluation chunks" in err and "--method random" in err
    assert (folder / "examples.png").read_bytes() == drawn  # left as it was


def test_two_worker_processes_give_the_records_of_one(task, tmp_path, monkeypatch):
    keys = ("object", "sample_index", "valid", "avpp_distance", "robustness", "quality", "T_cam_obj", "T_cam_gcp")
    out = []
    for workers in (1, 2):
        monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / f"data{workers}"))
        monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / f"results{workers}"))
        evaluate(task, "centroid", workers=workers, write_results=False)
        out.append([{k: r[k] for k in keys} for r in records(task, "centroid")])
    assert len(out[0]) == 2 and out[0] == out[1]


def test_a_failing_predict_batch_is_said_once_counted_and_falls_back_to_predict(task, fresh):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = evaluate(task, "batch-raises", workers=1, method=BatchRaises())
    said = [w for w in caught if "predict_batch" in str(w.message)]
    assert len(said) == 1  # 2 chunks failed, said once
    assert "BatchRaises.predict_batch raised ValueError: batch boom" in str(said[0].message)
    assert res.provenance["predict_batch_failures"] == 2 == res.provenance["chunks"]
    assert "batch boom" in res.provenance["predict_batch_error"]
    prov = json.loads((res.folder / "provenance.json").read_text())
    assert prov["predict_batch_failures"] == 2
    recs = records(task, "batch-raises")
    assert [r["status"] for r in recs] == ["ok", "ok"]  # the per-image fallback gave every sample its grasp


# ---------------------------------------------------------------------- fail fast
@pytest.fixture
def no_stage(monkeypatch):
    """Every stage of `run` replaced by one that records that it ran."""
    from graspbench import pipeline

    ran: list[str] = []
    for name in ("stage_hands", "stage_objects", "stage_plan", "stage_dataset", "stage_train", "stage_evaluate"):
        monkeypatch.setattr(pipeline, name, lambda *a, _n=name, **k: ran.append(_n) or "")
    return ran


def test_run_with_an_unusable_method_fails_before_any_stage(task, fresh, no_stage, capsys):
    from graspbench.cli import main
    from graspbench.pipeline import run_available_stages

    with pytest.raises(MethodError, match="'nosuch.module:Cls': cannot import module 'nosuch.module'"):
        run_available_stages(task="tiny", method="nosuch.module:Cls")
    assert main(["run", "--task", "tiny", "--method", "nosuch.module:Cls"]) == 2
    assert "nosuch.module" in capsys.readouterr().err
    with pytest.raises(MethodError, match="graspbench.methods:NoSuchClass.*has no 'NoSuchClass'"):
        run_available_stages(task="tiny", method="graspbench.methods:NoSuchClass")
    with pytest.raises(MethodError, match="no checkpoint folder"):
        run_available_stages(task="tiny", method="dcnn:/nonexistent/model")
    assert no_stage == []


def test_run_with_a_model_folder_without_training_depth_fails_before_any_stage(task, fresh, no_stage, tmp_path):
    """An older model folder: a named error saying how to add the statistic, before any stage."""
    import shutil

    from graspbench import paths
    from graspbench.pipeline import run_available_stages
    from graspbench.training_depth import TrainingDepthError

    old = tmp_path / "old-model"
    shutil.copytree(paths.REPO_ROOT / "assets" / "models" / "table1-cpu", old,
                    ignore=shutil.ignore_patterns("training_depth.json", "*.png", "metrics*"))
    with pytest.raises(TrainingDepthError, match=r"old-model: the model folder has no training_depth.json.*"
                                                 r"python -m graspbench dataset depth --task TASK --model .*old-model"):
        run_available_stages(task="tiny", method=f"dcnn:{old}")
    with pytest.raises(TrainingDepthError, match="dataset depth"):
        load_method(f"dcnn:{old}", task)
    assert no_stage == []


def test_the_oracle_with_a_hull_scored_grasp_database_fails_before_any_stage(task, env, fresh, no_stage):
    from graspbench.grasp_db import db_path, read_db, write_db
    from graspbench.pipeline import run_available_stages

    db = read_db(env["data"] / "grasps" / task.config["hand"] / "ball.npz")
    assert db.meta["quality_mesh"] == "surface"
    del db.meta["quality_mesh"]  # as written before quality moved to the surface mesh
    write_db(db, db_path(task.config["hand"], "ball"))
    with pytest.raises(MethodError, match=r"ball .*convex hulls.*plan --objects ball --hand armar3_right --seed 0 "
                                          r"--grasps 8 --force"):
        run_available_stages(task="tiny", method="oracle")
    assert no_stage == []


def test_a_good_method_passes_the_checks_and_the_stages_run(task, fresh, no_stage):
    from graspbench.pipeline import preflight, run_available_stages

    from graspbench import paths

    shipped = paths.REPO_ROOT / "assets" / "models" / "table1-cpu"
    assert "training depth 394.9 mm" in preflight(task, f"dcnn:{shipped}")
    run_available_stages(task="tiny", method="centroid")
    assert no_stage == ["stage_hands", "stage_objects", "stage_evaluate"]
