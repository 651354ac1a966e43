"""`run` as a user meets it (issue 22): a run's identity is its content (a subset never writes into the
task's folders), a hung `predict` times out and its worker is replaced, every-sample-failed exits 3,
task files anywhere, objects added to a set never change a shipped task, and the messages.

Real rendering, MuJoCo and scoring, no mocks, on a private asset folder with two procedural objects and
a private task `duo` (2 samples per object, 2 displaced copies) with data and results in temporary
folders. The methods that hang are a plug-in module written into a temporary folder (importable by
the spawned workers too).
"""

import json
import os
import re
import textwrap

import pytest
from conftest import make_private_assets, private_environment

from graspbench.benchmark import (EvaluationConfig, EvaluationError, evaluate, read_chunk, results_folder,
                                  run_identity, work_dir)
from graspbench.cli import main
from graspbench.tasks import TaskError, load_task

OBJECTS = {"ball": ("sphere", "radius = 0.03"), "cube": ("box", "size = [0.05, 0.05, 0.05]")}

TASK = """name = "duo"
hand = "armar3_right"
[objects]
train = ["ball"]
eval = ["ball", "cube"]
[camera]
width = 200
height = 200
fovy_deg = 55.0
[planner]
grasps = 8
[evaluation]
samples_per_object = 2
perturbations = 2
chunk_size = 1
bootstrap = 20
protocols = ["simox"]
"""

METHODS = '''
import os
import time

from graspbench.methods import CentroidMethod, GraspMethod


class Hangs(GraspMethod):
    """predict never returns; it leaves its process id in $HANG_PIDS first."""

    name = "hangs"
    z_compensation = False

    def predict(self, depth, camera=None):
        folder = os.environ.get("HANG_PIDS")
        if folder:
            open(os.path.join(folder, str(os.getpid())), "a").close()
        time.sleep(10 ** 6)


def hung_then_next_unit():
    """A process a timed-out predict left hung (as on a Ray worker) that is handed its next unit."""
    from graspbench import benchmark

    benchmark._WORKER["hung"] = True
    benchmark.evaluate_chunk({"exit_if_hung": True})
    raise SystemExit(0)  # not reached when the worker exits as it should


class Named(CentroidMethod):
    """The centroid grasp under a name of its own."""

    name = "my-centroid"
'''


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("assets")
    make_private_assets(root, OBJECTS)
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "duo.toml").write_text(TASK)
    plug = tmp_path_factory.mktemp("plugins")
    (plug / "hang_methods.py").write_text(METHODS)
    mp = pytest.MonkeyPatch()
    private_environment(mp, tmp_path_factory, assets=root, tasks=tasks, data=tmp_path_factory.mktemp("data"),
                        results=tmp_path_factory.mktemp("results"))
    mp.syspath_prepend(str(plug))  # spawned workers get the parent's sys.path
    yield {"tasks": tasks, "assets": root}
    mp.undo()


@pytest.fixture
def task():
    return load_task("duo")


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    return tmp_path


def snapshot(*folders) -> dict[str, bytes]:
    """Every file under `folders` (lock files aside) → its bytes."""
    out = {}
    for folder in folders:
        for p in sorted(folder.rglob("*")):
            if p.is_file() and not p.name.endswith(".lock"):
                out[str(p)] = p.read_bytes()
    return out


def chunks(task, spec) -> list[dict]:
    folder = work_dir(run_identity(task).name, spec.replace(":", "-")) / "chunks"
    return [json.loads(f.read_text()) for f in sorted(folder.glob("*.json"))]


# ---------------------------------------------------------------------- a run's identity
def test_a_subset_run_leaves_the_task_folders_byte_identical(task, fresh, capsys):
    from graspbench.paths import results_dir
    from graspbench.robustness_curve import CurveConfig, curve_folder, run_curve

    full = evaluate(task, "centroid", workers=1)
    own, work = results_folder("duo", "centroid"), work_dir("duo", "centroid")
    assert full.folder == own and full.provenance["as_written"] is True
    assert full.provenance["objects"] == ["ball", "cube"] and full.provenance["n_objects"] == 2
    before = snapshot(own, work)
    assert len(before) > 6

    sub = task.with_overrides(objects={"eval": ["ball"]})
    ident = run_identity(sub)
    assert not ident.as_written and ident.differences == ("objects.eval",)
    assert ident.name == f"duo~{ident.hash12}" and len(ident.hash12) == 12
    # write_results=False: nothing under any results folder, the task's chunks untouched
    evaluate(sub, "centroid", workers=1, write_results=False)
    assert snapshot(own, work) == before
    assert not results_folder(ident.name, "centroid").exists()
    # the Python API, writing: its own folder
    res = evaluate(sub, "centroid", workers=1)
    assert res.folder == results_dir() / ident.name / "centroid"
    assert snapshot(own, work) == before
    meta = json.loads((res.folder / "table1.json").read_text())["meta"]
    assert meta["as_written"] is False and meta["objects"] == ["ball"] and meta["n_objects"] == 1
    assert meta["task"] == ident.name and meta["task_name"] == "duo"
    assert meta["command"] == "python -m graspbench run --task duo --objects ball --method centroid"
    # other copies: another run again; an override no command reproduces records none
    other = evaluate(task.with_overrides(evaluation={"perturbations": 1}), "centroid", workers=1)
    assert other.folder.parent.name.startswith("duo~") and other.folder != res.folder
    assert other.provenance["command"] is None and other.provenance["differs_from_task_file"] == [
        "evaluation.perturbations"]
    assert snapshot(own, work) == before
    # the command line: the same content, the same folder (nothing recomputed); the task's untouched
    capsys.readouterr()
    assert main(["run", "--task", "duo", "--method", "centroid", "--workers", "1", "--objects", "ball"]) == 0
    err = capsys.readouterr().err
    assert f"results/{ident.name}/" in err and "failed samples: 0 of 2" in err
    assert "warning: 1 object(s) in both the training and the evaluation set" in err and "ball" in err
    assert "0 samples evaluated, 2 kept" in err
    assert snapshot(own, work) == before
    board = (results_dir() / "leaderboard.md").read_text()
    assert re.search(rf"\| {re.escape(ident.name)} ‡ \| armar3_right \| centroid \| simox \| 1 \|", board), board
    assert re.search(r"\| duo \| armar3_right \| centroid \| simox \| 2 \|", board), board
    # an unknown object: the option and the name
    assert main(["run", "--task", "duo", "--method", "centroid", "--objects", "nosuch"]) == 2
    assert "--objects nosuch" in capsys.readouterr().err
    # a robustness curve of a subset goes to the subset's folder, not the task's
    cfg = CurveConfig(objects=("ball",), samples_per_object=1, perturbations=2, scales=(1.0,), bootstrap=10)
    assert curve_folder(task, "centroid", cfg) == res.folder
    assert curve_folder(task, "centroid", CurveConfig()) == own
    curve, files = run_curve(task, "centroid", cfg)
    assert files["json"].parent == res.folder and curve["objects"] == ["ball"]
    assert snapshot(own, work) == before


def test_a_task_file_anywhere(task, fresh, tmp_path, capsys):
    elsewhere = tmp_path / "mine"
    elsewhere.mkdir()
    mine = elsewhere / "mycubes.toml"
    mine.write_text(TASK.replace('name = "duo"', 'name = "mycubes"').replace('eval = ["ball", "cube"]',
                                                                           'eval = ["cube"]'))
    assert main(["run", "--task", str(mine), "--method", "centroid", "--workers", "1"]) == 0
    folder = results_folder("mycubes", "centroid")
    meta = json.loads((folder / "table1.json").read_text())["meta"]
    assert meta["as_written"] is True and meta["objects"] == ["cube"]
    assert meta["command"] == f"python -m graspbench run --task {mine} --method centroid"
    assert "failed samples: 0 of 2" in capsys.readouterr().err
    # a file elsewhere with a shipped task's name but other content cannot write into that task's folder
    imposter = elsewhere / "duo.toml"
    imposter.write_text(TASK.replace('eval = ["ball", "cube"]', 'eval = ["cube"]'))
    t = load_task(imposter)
    ident = run_identity(t)
    assert not ident.as_written and ident.name.startswith("duo~")
    assert run_identity(load_task("duo")).as_written


# ---------------------------------------------------------------------- a hung method
@pytest.mark.timeout(600)
def test_a_hung_predict_times_out_its_worker_is_replaced_and_the_run_exits_3(task, fresh, tmp_path, monkeypatch,
                                                                              capsys):
    from graspbench.paths import results_dir

    pids = tmp_path / "pids"
    pids.mkdir()
    monkeypatch.setenv("HANG_PIDS", str(pids))
    spec = "hang_methods:Hangs"
    # two local worker processes, four chunks: each chunk's worker is left hung, so each is replaced
    res = evaluate(task, spec, workers=2, predict_timeout=0.5)
    recs = [r for c in chunks(task, spec) for r in c["records"]]
    assert len(recs) == 4
    assert all(r["status"] == "failed" and r["reason"] == "timed out after 0.5 s" for r in recs)
    assert all(c["timed_out"] == [c["start"]] and c["worker_hung"] for c in chunks(task, spec))
    assert len(list(pids.iterdir())) == 4  # four processes: every hung worker was replaced
    assert res.all_failed and res.failures == {"failed": 4, "samples": 4, "reasons": [["timed out after 0.5 s", 4]]}
    assert not (res.folder / "table1.json").exists() and (res.folder / "samples.csv").is_file()
    prov = json.loads((res.folder / "provenance.json").read_text())
    assert prov["timed_out_samples"] == 4 and prov["predict_timeout"] == 0.5 and prov["all_failed"] is True
    # resuming: the same limit keeps them; a longer one might let them answer, so they are recomputed
    c0 = sorted((work_dir("duo", spec.replace(":", "-")) / "chunks").glob("*.json"))[0]
    key = json.loads(c0.read_text())["key"]
    assert read_chunk(c0, key, 0.5) is not None and read_chunk(c0, key, 0.4) is not None
    assert read_chunk(c0, key, 5.0) is None
    # the command line, in this process: the reason, the count, exit status 3, no leaderboard row
    capsys.readouterr()
    assert main(["run", "--task", "duo", "--method", spec, "--workers", "1", "--predict-timeout", "1"]) == 3
    err = capsys.readouterr().err
    assert "failed samples: 4 of 4" in err and "4× timed out after 1 s" in err and "exit status 3" in err
    board = results_dir() / "leaderboard.md"
    assert not board.exists() or "hangs" not in board.read_text()
    # the timeout is not part of the evaluation key; it is checked like any [evaluation] key
    with pytest.raises(EvaluationError, match="predict_timeout must be a number of seconds > 0"):
        EvaluationConfig.from_section({"predict_timeout": 0})
    assert EvaluationConfig.from_section({}).predict_timeout == 120.0


def test_a_worker_left_hung_exits_before_its_next_unit_when_asked():
    """What a Ray worker does (`exit_if_hung`): it exits, and Ray runs the unit on a fresh worker."""
    import multiprocessing

    import hang_methods

    p = multiprocessing.get_context("spawn").Process(target=hang_methods.hung_then_next_unit)
    p.start()
    p.join(300)
    assert p.exitcode == 75


def test_a_plug_in_method_is_shown_under_its_name_and_progress_counts_what_is_on_disk(task, fresh):
    from graspbench.paths import results_dir

    seen = []

    def progress(ev) -> None:  # at every event: `done` is what the chunk files on disk hold
        folder = work_dir("duo", "hang_methods-Named") / "chunks"
        on_disk = sum(len(json.loads(f.read_text())["records"]) for f in folder.glob("*.json")) if folder.is_dir() else 0
        seen.append((ev.kind, ev.done, on_disk, ev.running))

    res = evaluate(task, "hang_methods:Named", workers=1, progress=progress)
    assert [k for k, *_ in seen].count("sample") == 4 and [k for k, *_ in seen].count("chunk") == 4
    assert all(done == on_disk for _, done, on_disk, _ in seen), seen
    assert [r for k, _, _, r in seen if k == "sample"] == [1, 1, 1, 1]  # computed, not yet written
    assert res.folder.name == "hang_methods-Named"  # the folder: the spec made safe
    assert res.provenance["method_name"] == "my-centroid"
    assert "method `my-centroid`" in (res.folder / "table1.md").read_text()
    board = (results_dir() / "leaderboard.md").read_text()
    assert "| duo | armar3_right | my-centroid |" in board and "hang_methods" not in board


# ---------------------------------------------------------------------- objects added to a set
def test_adding_an_evaluation_object_changes_no_shipped_task(tmp_path, monkeypatch, capsys):
    from graspbench import paths
    from graspbench.cli.objects import set_note

    monkeypatch.setenv("GRASPBENCH_ASSETS", str(paths.REPO_ROOT / "assets"))  # the shipped objects
    shipped = {t: load_task(paths.REPO_ROOT / "tasks" / f"{t}.toml") for t in ("table1", "table1-quick")}
    assets = tmp_path / "assets"
    (assets / "objects").mkdir(parents=True)
    os.symlink(paths.REPO_ROOT / "assets" / "hands", assets / "hands")
    for folder in (paths.REPO_ROOT / "assets" / "objects").iterdir():
        if (folder / "object.toml").is_file():
            os.symlink(folder, assets / "objects" / folder.name)
    (assets / "objects" / "my_mug").mkdir()
    (assets / "objects" / "my_mug" / "object.toml").write_text(textwrap.dedent("""\
        name = "my_mug"
        set = "eval"
        source = "test"
        license = "MIT"
        mass = 0.2
        friction = 0.8
        [procedural]
        shape = "sphere"
        radius = 0.04
    """))
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    (tasks / "byset.toml").write_text('name = "byset"\n[objects]\ntrain = ["ball"]\neval = "eval"\n')
    monkeypatch.setenv("GRASPBENCH_ASSETS", str(assets))
    monkeypatch.setenv("GRASPBENCH_TASKS", str(tasks))
    for name, before in shipped.items():
        after = load_task(paths.REPO_ROOT / "tasks" / f"{name}.toml")
        assert after.config["objects"]["eval"] == before.config["objects"]["eval"] and len(after.config["objects"]["eval"]) == 19
        assert after.hash == before.hash  # every result key stays
    assert "my_mug" in load_task("byset").config["objects"]["eval"]  # a task that names the set takes it
    note = "\n".join(set_note("my_mug", "eval"))
    assert "no task file was edited" in note and "byset" in note and "--task path/to/mine.toml" in note


# ---------------------------------------------------------------------- messages
def test_section_key_errors_name_the_file_and_suggest(env, tmp_path):
    bad = tmp_path / "badexec.toml"
    bad.write_text(TASK.replace('name = "duo"', 'name = "badexec"') + "[execution]\nstepp = 0.01\n")
    with pytest.raises(TaskError, match=rf"{re.escape(str(bad))} \[execution\]: unknown key 'stepp' \(did you mean step"):
        load_task(bad)
    bad.write_text(TASK.replace('name = "duo"', 'name = "badexec"') + "[execution]\nstep = -1\n")
    with pytest.raises(TaskError, match=rf"{re.escape(str(bad))}: \[execution\] step must be a positive number"):
        load_task(bad)
    ev = tmp_path / "badeval.toml"
    ev.write_text(TASK.replace('name = "duo"', 'name = "badeval"').replace("bootstrap = 20", "bootstrapp = 20"))
    with pytest.raises(EvaluationError, match=rf"{re.escape(str(ev))}: \[evaluation\]: unknown key 'bootstrapp' "
                                              r"\(did you mean 'bootstrap'\?\)"):
        EvaluationConfig.for_task(load_task(ev))


def test_an_unknown_hand_names_the_hand_registry_not_the_task_file(env, capsys):
    with pytest.raises(TaskError) as exc:
        load_task("duo", hand="armar3_rigth")
    msg = str(exc.value)
    assert msg.startswith("--hand 'armar3_rigth': no such hand in the hand registry") and "duo.toml" not in msg
    assert "did you mean armar3_right" in msg and "hands list" in msg
    assert main(["run", "--task", "duo", "--hand", "nosuch", "--method", "centroid"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --hand 'nosuch'") and "duo.toml" not in err


def test_a_corrupt_grasp_database_names_a_command_that_exists(tmp_path):
    from graspbench.errors import GraspbenchError
    from graspbench.grasp_db import read_db

    path = tmp_path / "grasps" / "armar3_right" / "ball.npz"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a zip file")
    with pytest.raises(GraspbenchError) as exc:
        read_db(path)
    msg = str(exc.value)
    assert "pass --force" not in msg
    assert "python -m graspbench plan --objects ball --hand armar3_right --force" in msg and "next `run`" in msg


def test_command_line_errors_are_spelt_error_colon_lower_case():
    """Every message the CLI prints as an error starts with "error:" (the one spelling)."""
    from graspbench import paths

    offenders = []
    for p in sorted((paths.REPO_ROOT / "graspbench").rglob("*.py")):
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if re.search(r"""(print|_log)\(f?["'](Error|ERROR):""", line):
                offenders.append(f"{p.name}:{i}: {line.strip()}")
    assert offenders == []
