"""Any hand through the pipeline (issue 13): a broken hand folder stops nothing else, everything cached
per hand is keyed by the hand's content, `--hand` on the command line, dcnn availability per hand, the
planner's acceptance protocol per hand, and the hand on the leaderboard.

Real MuJoCo scenes, the repository's hands (copied into a private asset folder so the tests can add a
broken folder and edit copies), procedural objects, a private task; no mocks.
"""

import json
import os
import shutil

import pytest
from conftest import PROCEDURAL_OBJECT_TOML, private_environment

from graspbench import paths
from graspbench.cli import main
from graspbench.errors import SpecError
from graspbench.grasp_db import db_path, read_db

# a 50 x 30 x 60 mm box: the parallel gripper's pads close on it in a few % of attempts
OBJECTS = {"box": ("box", "size = [0.05, 0.03, 0.06]")}

TASK = """name = "tiny"
hand = "armar3_right"
[objects]
train = ["box"]
eval = ["box"]
[camera]
width = 200
height = 200
fovy_deg = 55.0
[planner]
seed = 0
grasps = 4
max_attempts = 400
[evaluation]
samples_per_object = 2
perturbations = 4
chunk_size = 1
bootstrap = 20
"""

# like tasks/table1-quick.toml: the task names the shipped (ARMAR-III) checkpoint
QUICK = TASK.replace('name = "tiny"', 'name = "quick"') + 'checkpoint = "table1-cpu"\n'

BROKEN_TOML = """name = "broken_hand"
urdf = "parallel_gripper.urdf"
base_body = "base_link"
gcp_site = "gcp"
tcp_site = "tcp"
[[actors]]
name = "left"
joints = ["no_such_joint"]
[sites.gcp]
body = "base_link"
[sites.tcp]
body = "base_link"
"""


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("assets")
    shutil.copytree(paths.REPO_ROOT / "assets" / "hands", root / "hands")
    os.symlink(paths.REPO_ROOT / "assets" / "models", root / "models")
    (root / "objects").mkdir()
    for name, (shape, params) in OBJECTS.items():
        (root / "objects" / name).mkdir()
        (root / "objects" / name / "object.toml").write_text(PROCEDURAL_OBJECT_TOML.format(name=name, shape=shape,
                                                                                           params=params))
    broken = root / "hands" / "broken_hand"
    broken.mkdir()
    shutil.copy(root / "hands" / "parallel_gripper" / "parallel_gripper.urdf", broken)
    (broken / "hand.toml").write_text(BROKEN_TOML)
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "tiny.toml").write_text(TASK)
    (tasks / "quick.toml").write_text(QUICK)
    mp = pytest.MonkeyPatch()
    out = private_environment(mp, tmp_path_factory, assets=root, tasks=tasks, data=tmp_path_factory.mktemp("data"),
                              results=tmp_path_factory.mktemp("results"))
    yield out
    mp.undo()


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("GRASPBENCH_RESULTS", str(tmp_path / "results"))
    return tmp_path


def copy_hand(env, src: str, name: str):
    folder = env["assets"] / "hands" / name
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(env["assets"] / "hands" / src, folder)
    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace(f'name = "{src}"', f'name = "{name}"'))
    return folder


# ---------------------------------------------------------------------- isolation (bug 4)
def test_a_broken_hand_folder_is_listed_with_its_error(env, capsys):
    from graspbench.hands.registry import scan_hands

    entries = {e.name: e for e in scan_hands()}
    assert entries["armar3_right"].ok and entries["parallel_gripper"].ok
    bad = entries["broken_hand"]
    assert not bad.ok
    assert "broken_hand/hand.toml" in bad.error and "actors[0].joints" in bad.error and "no_such_joint" in bad.error
    assert main(["hands", "list"]) == 1
    out = capsys.readouterr().out
    assert "armar3_right" in out and "parallel_gripper" in out and "BROKEN" in out
    assert "actors[0].joints: unknown joint 'no_such_joint'" in out


def test_run_for_a_good_hand_proceeds_beside_a_broken_folder(env, fresh, capsys):
    from graspbench.pipeline import stage_hands
    from graspbench.tasks import load_task

    assert "armar3_right" in stage_hands(load_task("tiny"))  # was: every hand loaded, the broken one raised
    assert main(["run", "--task", "tiny", "--method", "centroid", "--workers", "1"]) == 0
    assert (paths.results_dir() / "tiny" / "centroid" / "table1.json").is_file()


def test_a_task_naming_the_broken_hand_fails_fast_with_its_error(env, fresh, capsys):
    assert main(["run", "--task", "tiny", "--hand", "broken_hand", "--method", "centroid", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "broken_hand/hand.toml" in err and "actors[0].joints" in err and "no_such_joint" in err
    assert "[1/" not in err  # no stage started
    assert not (paths.results_dir() / "tiny@broken_hand").exists()
    assert main(["plan", "--hand", "broken_hand", "--objects", "box", "--workers", "1"]) == 2
    assert "no_such_joint" in capsys.readouterr().err


# ---------------------------------------------------------------------- content hash (bug 6)
MESH_HAND = """<mujoco model="mesh_hand">
  <compiler meshdir="meshes"/>
  <asset><mesh name="pad" file="pad.stl"/></asset>
  <worldbody>
    <body name="base">
      <geom type="box" size="0.02 0.02 0.01"/>
      <site name="gcp" pos="0 0 0.05"/>
      <site name="tcp" pos="0 0 0.06"/>
      <body name="finger" pos="0 0.03 0.04">
        <joint name="slide" type="slide" axis="0 -1 0" range="0 0.03"/>
        <geom type="mesh" mesh="pad"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
MESH_HAND_TOML = """name = "mesh_hand"
mjcf = "mesh_hand.xml"
base_body = "base"
gcp_site = "gcp"
tcp_site = "tcp"
static_links = ["base"]
[[actors]]
name = "finger"
joints = ["slide"]
"""


def test_the_hand_hash_covers_manifest_model_and_every_mesh(tmp_path):
    import trimesh

    from graspbench.hands import load_hand
    from graspbench.hands.registry import hand_hash, model_files

    folder = tmp_path / "mesh_hand"
    (folder / "meshes").mkdir(parents=True)
    (folder / "mesh_hand.xml").write_text(MESH_HAND)
    (folder / "hand.toml").write_text(MESH_HAND_TOML)
    (folder / "README.md").write_text("a test hand\n")
    trimesh.creation.box([0.02, 0.005, 0.04]).export(folder / "meshes" / "pad.stl")
    hand = load_hand(folder)
    h0 = hand_hash(hand)
    assert any(name.startswith("asset:pad") for name in model_files(hand))
    (folder / "README.md").write_text("not read by the model\n")
    assert hand_hash(load_hand(folder)) == h0
    trimesh.creation.box([0.02, 0.006, 0.04]).export(folder / "meshes" / "pad.stl")  # the mesh changed
    h1 = hand_hash(load_hand(folder))
    assert h1 != h0
    (folder / "hand.toml").write_text("closing_step = 0.001\n" + MESH_HAND_TOML)  # the manifest changed
    assert hand_hash(load_hand(folder)) not in (h0, h1)


def test_armar3_keeps_the_hash_its_databases_were_planned_with():
    """A hand whose model reads no files hashes as before (MJCF text, then manifest), so the grasp
    databases already planned for ARMAR-III stay valid."""
    import hashlib

    from graspbench.hands import load_hand
    from graspbench.hands.registry import hand_hash

    hand = load_hand(paths.REPO_ROOT / "assets" / "hands" / "armar3_right")
    old = hashlib.sha256(hand.mjcf_xml().encode())
    old.update(hand.manifest.read_bytes())
    assert hand_hash(hand) == old.hexdigest()[:16]


def test_editing_hand_toml_replans_and_force_always_replans(env, fresh):
    from graspbench.hands import load_hand
    from graspbench.hands.registry import hand_hash
    from graspbench.planner import get_config, plan_objects

    folder = copy_hand(env, "parallel_gripper", "gripper_copy")
    cfg = get_config("default", grasps=2, max_attempts=300)
    [first] = plan_objects(["box"], hand="gripper_copy", config=cfg, workers=1)
    assert first.status == "complete" and first.accepted == 2
    db = read_db(db_path("gripper_copy", "box"))
    assert db.meta["hand_hash"] == hand_hash(load_hand("gripper_copy"))
    assert db.meta["config"]["protocol"] == "soft"  # the hand's acceptance protocol, recorded concretely
    [again] = plan_objects(["box"], hand="gripper_copy", config=cfg, workers=1)
    assert again.status == "skipped"

    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace("closing_step = 0.0005", "closing_step = 0.0004"))
    [edited] = plan_objects(["box"], hand="gripper_copy", config=cfg, workers=1)
    assert edited.status == "complete" and "replaced" in edited.message and "hand hash" in edited.message
    assert edited.new_attempts == edited.attempts  # planned again from attempt 0, not "skipped"
    assert read_db(db_path("gripper_copy", "box")).meta["hand_hash"] == hand_hash(load_hand("gripper_copy"))

    [forced] = plan_objects(["box"], hand="gripper_copy", config=cfg, workers=1, force=True)
    assert forced.status == "complete" and forced.new_attempts == forced.attempts and "replaced" in forced.message
    shutil.rmtree(folder)


def test_readers_of_a_database_refuse_or_replan_another_hand_hash(env, fresh):
    """The oracle refuses a grasp database of an edited hand; the dataset stage plans it again."""
    import time

    from graspbench.dataset import DatasetError, _grasp_databases
    from graspbench.grasp_db import GraspDatabaseError
    from graspbench.methods.baselines import OracleMethod
    from graspbench.planner import plan_objects
    from graspbench.tasks import load_task, planner_config

    folder = copy_hand(env, "parallel_gripper", "gripper_stale")
    task = load_task("tiny", "gripper_stale")
    plan_objects(["box"], hand="gripper_stale", config=planner_config(task.config["planner"]), workers=1)
    assert len(OracleMethod.for_task(task).poses("box")) == 4
    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace("closing_step = 0.0005", "closing_step = 0.0004"))
    with pytest.raises(GraspDatabaseError, match=r"box.npz: planned with another model of hand 'gripper_stale'.*"
                                                 r"plan --hand gripper_stale --objects box"):
        OracleMethod.for_task(task).poses("box")
    with pytest.raises(DatasetError, match=r"no grasp database for box \(hand gripper_stale, hash "):
        _grasp_databases(task, False, None, time.perf_counter())
    dbs, planned = _grasp_databases(task, True, None, time.perf_counter())
    assert planned == ["box"] and dbs["box"]["grasps"] == 4
    assert len(OracleMethod.for_task(task).poses("box")) == 4
    shutil.rmtree(folder)


def test_an_edited_hand_changes_dataset_and_evaluation_keys(env):
    from graspbench.benchmark import evaluation_key
    from graspbench.tasks import load_task

    folder = copy_hand(env, "parallel_gripper", "gripper_keys")
    t0 = load_task("tiny", "gripper_keys")
    before = (t0.stage_hash("dataset"), t0.stage_hash("planner"), evaluation_key(t0, "oracle", "f"))
    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace("closing_step = 0.0005", "closing_step = 0.0004"))
    t1 = load_task("tiny", "gripper_keys")
    after = (t1.stage_hash("dataset"), t1.stage_hash("planner"), evaluation_key(t1, "oracle", "f"))
    assert t1.config == t0.config and all(a != b for a, b in zip(before, after))
    shutil.rmtree(folder)


def test_an_edited_object_changes_the_evaluation_key_and_a_replanned_database_the_oracles(env):
    """Results are keyed by what they are computed from: the evaluation objects' files (object.toml,
    mesh) and, for the oracle, the grasp databases it reads."""
    from graspbench.benchmark import evaluation_key, method_fingerprint
    from graspbench.grasp_db import db_path
    from graspbench.methods.baselines import OracleMethod
    from graspbench.tasks import load_task

    task = load_task("tiny")
    toml = env["assets"] / "objects" / "box" / "object.toml"
    text = toml.read_text()
    before = evaluation_key(task, "oracle", "f")
    assert evaluation_key(task, "oracle", "f") == before  # a pure function of the files
    try:
        toml.write_text(text.replace("size = [0.05, 0.03, 0.06]", "size = [0.05, 0.03, 0.061]"))
        assert evaluation_key(load_task("tiny"), "oracle", "f") != before
    finally:
        toml.write_text(text)
    assert evaluation_key(load_task("tiny"), "oracle", "f") == before

    oracle = OracleMethod.for_task(task)
    path = db_path(task.config["hand"], "box")
    had = path.read_bytes() if path.is_file() else None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"one database")
        fp1 = method_fingerprint(oracle, ["box"])
        path.write_bytes(b"another database")
        assert method_fingerprint(oracle, ["box"]) != fp1
        assert oracle.input_digests(["box"])["box"] is not None
    finally:
        if had is None:
            path.unlink()
        else:
            path.write_bytes(had)
    assert OracleMethod.for_task(task).input_digests(["no_such_object"]) == {"no_such_object": None}


# ---------------------------------------------------------------------- --hand
def test_task_with_another_hand_has_its_own_name_paths_and_keys(env):
    from graspbench.benchmark import evaluation_key, results_folder, run_command, work_dir
    from graspbench.dataset import dataset_dir
    from graspbench.tasks import TaskError, load_task

    own = load_task("tiny")
    other = load_task("tiny", "parallel_gripper")
    assert other.name == "tiny@parallel_gripper" and other.config["hand"] == "parallel_gripper"
    assert load_task("tiny@parallel_gripper").config == other.config
    assert other.with_hand("armar3_right").name == "tiny" and load_task("tiny", "armar3_right").name == "tiny"
    assert results_folder(other.name, "oracle") == paths.results_dir() / "tiny@parallel_gripper" / "oracle"
    assert results_folder(own.name, "oracle") == paths.results_dir() / "tiny" / "oracle"  # unchanged
    assert work_dir(other.name, "oracle") != work_dir(own.name, "oracle")
    assert dataset_dir(other) != dataset_dir(own)
    assert evaluation_key(other, "oracle", "f") != evaluation_key(own, "oracle", "f")
    assert run_command(other, "oracle") == "python -m graspbench run --task tiny --hand parallel_gripper --method oracle"
    with pytest.raises(TaskError, match="no_such_hand.*known: .*parallel_gripper"):
        load_task("tiny", "no_such_hand")


def test_dcnn_without_a_model_for_the_hand_is_unavailable_before_any_work(env, fresh, capsys):
    from graspbench.methods.registry import DcnnUnavailable, dcnn_checkpoint
    from graspbench.tasks import load_task

    assert dcnn_checkpoint(load_task("quick")) == "table1-cpu"  # ARMAR-III: the shipped model
    with pytest.raises(DcnnUnavailable) as exc:
        dcnn_checkpoint(load_task("quick", "parallel_gripper"))
    msg = str(exc.value)
    assert "dcnn is unavailable for hand 'parallel_gripper'" in msg
    assert "'table1-cpu' (trained for armar3_right)" in msg and "train" in msg
    assert main(["run", "--task", "quick", "--hand", "parallel_gripper", "--method", "dcnn", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "dcnn is unavailable for hand 'parallel_gripper'" in err and "[1/" not in err
    assert main(["run", "--task", "quick", "--hand", "parallel_gripper", "--method", "dcnn:table1-cpu"]) == 2
    assert "trained for hand 'armar3_right'" in capsys.readouterr().err


def test_run_plan_and_dataset_build_take_hand_with_help(capsys):
    for cmd in (["run"], ["plan"], ["dataset", "build"], ["train"]):
        with pytest.raises(SystemExit):
            main([*cmd, "--help"])
        out = capsys.readouterr().out
        assert "--hand HAND" in out and "assets/hands" in out, cmd


def test_whole_pipeline_for_the_parallel_gripper(env, fresh, capsys):
    """plan → evaluate → table → leaderboard for another hand, reduced (1 object, 2 samples, 4 copies);
    the ARMAR-III results of the same task stay where they are."""
    assert main(["run", "--task", "tiny", "--method", "oracle", "--workers", "1"]) == 0
    assert main(["run", "--task", "tiny", "--hand", "parallel_gripper", "--method", "oracle", "--workers", "1"]) == 0
    mine = paths.results_dir() / "tiny@parallel_gripper" / "oracle"
    meta = json.loads((mine / "table1.json").read_text())["meta"]
    assert meta["hand"] == "parallel_gripper" and meta["protocol"] == "soft" and meta["task"] == "tiny@parallel_gripper"
    assert meta["command"] == "python -m graspbench run --task tiny --hand parallel_gripper --method oracle"
    armar = json.loads((paths.results_dir() / "tiny" / "oracle" / "table1.json").read_text())["meta"]
    assert armar["hand"] == "armar3_right" and armar["protocol"] == "simox"
    assert len(read_db(db_path("parallel_gripper", "box"))) == 4
    board = (paths.results_dir() / "leaderboard.md").read_text()
    assert "| tiny | armar3_right | oracle |" in board and "| tiny@parallel_gripper | parallel_gripper | oracle |" in board
    for cmd in (["run", "--task", "tiny", "--hand", "parallel_gripper", "--method", "centroid", "--workers", "1"],
                ["run", "--task", "tiny", "--hand", "parallel_gripper", "--method", "random", "--workers", "1"]):
        assert main(cmd) == 0, cmd


# ---------------------------------------------------------------------- acceptance protocol per hand (bug 5)
def test_the_gripper_is_accepted_under_its_soft_protocol_and_never_with_hard_contacts(env):
    from collections import Counter

    from graspbench.hands import load_hand
    from graspbench.objects import load_object
    from graspbench.planner import GraspPlanner, get_config

    hand, box = load_hand("parallel_gripper"), load_object("box")
    assert hand.protocol == "soft"
    base = GraspPlanner(hand, box, get_config("default"))
    assert base.config.protocol == "soft"
    assert base.config.min_quality == 0.0  # the hand's: every soft-contact force-closure grasp
    counts = {}
    # Simox's test with its slack calls a flat two-contact wrench space force closure; its quality
    # (about 0) fails the paper's 0.01 threshold
    for proto, mq in (("hand", None), ("classical", None), ("simox", 0.01)):
        p = GraspPlanner(hand, box, get_config("default", protocol=proto, min_quality=mq), scene=base.scene)
        counts[p.config.protocol] = Counter(p.attempt(0, k).outcome for k in range(150))
    assert counts["soft"]["accepted"] >= 4, counts
    assert counts["classical"]["accepted"] == 0 and counts["simox"]["accepted"] == 0, counts
    # the same pad contacts: hard point contacts are never force closure with two pads
    assert counts["classical"]["low_contacts"] == counts["soft"]["low_contacts"]
    assert counts["classical"]["not_force_closure"] == 150 - counts["classical"]["low_contacts"]


def test_an_unknown_hand_protocol_or_a_bad_threshold_is_a_named_error(env):
    from graspbench.hands import load_hand
    from graspbench.planner import PlannerError, get_config

    folder = copy_hand(env, "parallel_gripper", "gripper_bad_protocol")
    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace('protocol = "soft"', 'protocol = "squishy"'))
    with pytest.raises(SpecError, match=r"gripper_bad_protocol/hand.toml: protocol: 'squishy' is not a quality "
                                        r"protocol \(known: classical, simox, soft\)"):
        load_hand("gripper_bad_protocol")
    shutil.rmtree(folder)
    with pytest.raises(PlannerError, match="protocol='squishy'"):
        get_config("default", protocol="squishy")
    folder = copy_hand(env, "parallel_gripper", "gripper_bad_quality")
    toml = folder / "hand.toml"
    toml.write_text(toml.read_text().replace("min_quality = 0.0", "min_quality = -1"))
    with pytest.raises(SpecError, match=r"gripper_bad_quality/hand.toml: min_quality: -1 must be a finite number ≥ 0"):
        load_hand("gripper_bad_quality")
    shutil.rmtree(folder)


# ---------------------------------------------------------------------- leaderboard
def test_leaderboard_rows_name_their_hand(env, tmp_path):
    from graspbench import leaderboard
    from graspbench.report import aggregate, write_table

    eye = [[1.0 if i == j else 0.0 for j in range(4)] for i in range(4)]
    rec = {"object": "apple", "sample_index": 0, "status": "ok", "reason": "", "valid": True, "avpp_needed": False,
           "avpp_distance": 0.0, "avpp_freed": False, "z_shift": 0.0, "force_closure": True, "quality": 0.1,
           "epsilon": 0.01, "robustness": 0.5, "robustness_valid": 0.6, "contacts": 2, "T_cam_obj": eye,
           "T_cam_pred": eye, "T_cam_gcp": eye, "seconds": 0.1, "protocol": "simox",
           "protocols": {"simox": {"force_closure": True, "quality": 0.1, "robustness": 0.5, "robustness_valid": 0.6,
                                   "perturbation_force_closure": 1}}}
    for task, hand in (("table1-quick", "armar3_right"), ("table1-quick@parallel_gripper", "parallel_gripper")):
        write_table(tmp_path / task / "oracle", aggregate([rec], n_boot=5), title="t",
                    meta={"task": task, "method": "oracle", "hand": hand})
    md, csv_path = leaderboard.rebuild(tmp_path)
    text = md.read_text()
    assert "| table1-quick | armar3_right | oracle |" in text
    assert "| table1-quick@parallel_gripper | parallel_gripper | oracle |" in text
    assert "hand" in csv_path.read_text().splitlines()[0].split(",")
    # a table written before the hand was recorded: its task's hand
    assert leaderboard.hand_of("tiny", {}) == "armar3_right"
    assert leaderboard.hand_of("tiny@parallel_gripper", {}) == "parallel_gripper"
