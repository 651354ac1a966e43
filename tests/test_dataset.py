"""Training samples, the dataset on disk, its reader and CLI, and task files: real rendering, no mocks.

Objects live in a temporary asset folder (procedural: a 60 mm ball and a 40×60×110 mm box); their grasp
databases are written by hand with the grasp-database writer (GCPs 1 cm outside the surface, approach
axis pointing at the centre, from 26 directions × 2 rolls), so the tests do not depend on the planner.
"""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import make_private_assets, private_environment

from graspbench.dataset import (
    DEPTH_UNIT,
    REDRAW_REASONS,
    Dataset,
    DatasetError,
    ObjectGeometry,
    ObjectSampler,
    SampleConfig,
    build_dataset,
    dataset_dir,
    grasp_penalties,
    lateral_interval,
    random_rotation,
    read_shard,
    rotation_angles,
    sample_object_pose,
    verify_dataset,
)
from graspbench.grasp_db import GraspDatabase, db_path, read_db, write_db
from graspbench.render import PinholeCamera, backproject, gl_backend
from graspbench.tasks import TaskError, load_task
from graspbench.transforms import invert, look_at_z, make_pose, pose_from_xyz_rpy, rotation_about

HAND = "armar3_right"
OBJECTS = {"ball": ("sphere", "radius = 0.03"), "box": ("box", "size = [0.04, 0.06, 0.11]")}

TASK = """name = "{name}"
hand = "armar3_right"
[objects]
train = ["ball", "box"]
eval = ["ball"]
[camera]
width = 96
height = 96
[dataset]
seed = 3
samples_per_object = {n}
shard_size = {shard}
{extra}
[planner]
seed = 0
grasps = 40
[model]
anything = "goes here"
"""


def _grasps(geom: ObjectGeometry) -> list[dict]:
    """GCP 1 cm outside the surface along 26 directions (cube corners, edges, faces) × 2 rolls."""
    dirs = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)], float)
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    half = 0.5 * (geom.vertices.max(0) - geom.vertices.min(0))
    out = []
    for d in dirs:
        # where the ray from the centre leaves the bounding box (the ball: its sphere)
        t = min(h / abs(c) for h, c in zip(half, d) if abs(c) > 1e-9) if geom.name == "box" else half[0]
        p = geom.centre + (t + 0.01) * d
        for roll in (0.0, 1.3):
            R = look_at_z(-d) @ rotation_about([0, 0, 1], roll)
            out.append({
                "poses": make_pose(R, p), "preshape": "", "joints": np.zeros(10), "contact_link": np.zeros(2, int),
                "contact_points": np.zeros((2, 3)), "contact_normals": np.zeros((2, 3)), "contact_distances": np.zeros(2),
                "force_closure": True, "quality": 0.1, "epsilon": 0.05, "simox_quality": 0.1, "attempt": len(out),
                "surface_points": p - 0.01 * d, "surface_normals": d, "retreat": 0.01, "retries": 0,
            })  # fmt: skip
    return out


@pytest.fixture(scope="module", autouse=True)
def env(tmp_path_factory):
    """Private assets (hands linked in), tasks, cache and data for the whole module; grasp databases."""
    root = tmp_path_factory.mktemp("assets")
    make_private_assets(root, OBJECTS)
    tasks = tmp_path_factory.mktemp("tasks")
    (tasks / "t.toml").write_text(TASK.format(name="t", n=12, shard=5, extra=""))
    data = tmp_path_factory.mktemp("data")
    mp = pytest.MonkeyPatch()
    private_environment(mp, tmp_path_factory, assets=root, tasks=tasks, data=data)
    for name in OBJECTS:
        geom = ObjectGeometry.load(name)
        meta = {"hand": HAND, "object": name, "seed": 0, "joint_names": [f"j{i}" for i in range(10)],
                "link_names": ["a"], "config": {"protocol": "simox"}, "status": "complete"}
        write_db(GraspDatabase.from_grasps(meta, _grasps(geom)), db_path(HAND, name))
    yield {"assets": root, "tasks": tasks, "data": data}
    mp.undo()


def _task(env, name, n=12, shard=5, extra=""):
    (env["tasks"] / f"{name}.toml").write_text(TASK.format(name=name, n=n, shard=shard, extra=extra))
    return load_task(name)


def _fresh_data(env, monkeypatch, path):
    """Point GRASPBENCH_DATA at an empty folder holding a copy of the hand-made grasp databases."""
    shutil.copytree(env["data"] / "grasps", path / "grasps", ignore=shutil.ignore_patterns(".lock"))
    monkeypatch.setenv("GRASPBENCH_DATA", str(path))
    return path


def _shard_bytes(folder):
    return {p.name: p.read_bytes() for p in sorted((folder / "shards").glob("*.npz"))}


@pytest.fixture(scope="module")
def built(env):
    """The dataset of task "t" (2 objects × 12 samples, shards of 5), built in this process."""
    task = load_task("t")
    events = []
    r = build_dataset(task, workers=1, progress=events.append)
    return task, r, events


# ---------------------------------------------------------------------- samples and labels
def test_build_writes_shards_and_a_manifest(built):
    task, r, events = built
    assert r.path == dataset_dir(task) and r.path.name == f"t-{task.stage_hash('dataset')[:12]}"
    m = r.manifest
    assert m["complete"] and m["counts"]["samples"] == 24 and m["counts"]["per_object"] == {"ball": 12, "box": 12}
    assert [s["file"] for s in m["shards"]] == [f"shards/{o}-{i:04d}.npz" for o in ("ball", "box") for i in range(3)]
    assert [s["samples"] for s in m["shards"]] == [5, 5, 2] * 2
    assert m["task_hash"] == task.hash and m["format_version"] == 1 and m["render_backend"] == gl_backend()
    assert m["objects"]["ball"]["grasp_db"]["grasps"] == 40  # [planner] grasps = 40 of the 52 in the file
    assert events[0].kind == "start" and events[-1].kind == "done" and events[-1].samples_done == 24
    assert verify_dataset(r.path).ok


def test_the_manifest_records_the_images_mean_object_depth_and_redrawn_views_agree(built, tmp_path):
    """manifest "object_depth" = mean/std over images of each image's mean object-pixel depth; drawing
    the same training views again (`dataset depth` without the dataset) gives it to the 0.1 mm storage."""
    from graspbench import training_depth
    from graspbench.cli import main
    from graspbench.dataset import Dataset, dequantize_depth

    task, r, _ = built
    ds = Dataset(r.path)
    means = []
    for i in range(len(ds.shards)):
        for img in dequantize_depth(ds.load_shard(i, keys=("depth",))["depth"]).astype(np.float64):
            means.append(img[img > 0].mean())
    od = r.manifest["object_depth"]
    assert od["images"] == 24 and od["source"]["kind"] == "dataset manifest"
    assert od["mean_m"] == pytest.approx(np.mean(means), abs=1e-7)  # float32 images here, exact sums there
    assert od["std_m"] == pytest.approx(np.std(means), abs=1e-7)
    assert training_depth.from_dataset(r.path)["mean_m"] == od["mean_m"]
    redrawn = training_depth.from_views(task, 12)
    assert redrawn["images"] == 24 and redrawn["source"]["samples_per_object"] == 12
    assert redrawn["mean_m"] == pytest.approx(od["mean_m"], abs=5e-5)  # storage rounds to 0.1 mm
    # into a model folder (a folder with a config.json), from the manifest and by drawing the views again
    from graspbench.model.checkpoint import write_config
    from graspbench.model.config import get_config

    model = tmp_path / "model"
    model.mkdir()
    write_config(model, get_config("tiny"))
    assert main(["dataset", "depth", "--task", "t", "--model", str(model)]) == 0
    assert training_depth.read(model)["mean_m"] == od["mean_m"]
    assert main(["dataset", "depth", "--task", "t", "--model", str(model), "--views", "12"]) == 0
    assert training_depth.read(model)["mean_m"] == redrawn["mean_m"]


def test_labels_transform_back_to_the_database_grasp_and_are_the_penalty_argmin(built):
    task, r, _ = built
    ds = Dataset(r.path)
    phi = pose_from_xyz_rpy(task.config["dataset"]["phi"]["xyz"], task.config["dataset"]["phi"]["rpy"])
    theta, omega = task.config["dataset"]["theta"], task.config["dataset"]["omega"]
    for si, shard in enumerate(ds.shards):
        A = ds.load_shard(si, verify=True)
        grasps = read_db(db_path(HAND, shard["object"])).poses[:40]
        for k in range(len(A["label"])):
            T_obj_gcp = invert(A["object_pose"][k]) @ pose_from_xyz_rpy(A["label"][k, :3], A["label"][k, 3:])
            assert np.abs(T_obj_gcp - grasps[A["grasp_index"][k]]).max() < 1e-12  # float64 labels
            assert np.allclose(A["label_pose"][k], A["object_pose"][k] @ grasps[A["grasp_index"][k]], atol=1e-14)
            pen = grasp_penalties(A["object_pose"][k] @ grasps, phi, theta, omega)
            assert A["grasp_index"][k] == np.argmin(pen) and A["penalty"][k] == pytest.approx(pen.min(), abs=1e-12)
            assert 0.37 <= A["distance"][k] <= 0.47
        assert str(A["object"]) == shard["object"] and A["spawn_key"][0, 1] == A["sample_index"][0]


def test_views_differ_and_the_grasp_sits_on_the_rendered_surface(built):
    task, r, _ = built
    ds = Dataset(r.path)
    cam = ds.camera
    A = ds.load_shard(0)
    depth = A["depth"]
    for i in range(len(depth)):
        for j in range(i):
            assert not np.array_equal(depth[i], depth[j])
    for si in range(len(ds.shards)):
        A = ds.load_shard(si)
        for k in range(len(A["depth"])):
            pts = backproject(A["depth"][k] * DEPTH_UNIT, cam)
            gap = np.linalg.norm(pts - A["label"][k, :3], axis=1).min()
            assert gap < 0.03  # the GCPs are 1 cm off the surface, on the side facing the camera
            # and the object centre follows the pose: its projection is inside the silhouette's box
            c = A["object_pose"][k] @ np.append(ObjectGeometry.load(str(A["object"])).centre, 1.0)
            u, v = cam.project(c[None, :3])[0]
            rows, cols = np.nonzero(A["depth"][k])
            assert cols.min() <= u <= cols.max() + 1 and rows.min() <= v <= rows.max() + 1


def test_stored_depth_is_the_rendering_to_0_1_mm(built, env):
    task, r, _ = built
    ds = Dataset(r.path)
    geom = ObjectGeometry.load("box")
    sampler = ObjectSampler(geom, read_db(db_path(HAND, "box")).poses[:40], task.camera(),
                            SampleConfig.from_section(task.config["dataset"]))
    try:
        for k in (0, 7):
            s = sampler.sample(k)
            stored = ds.get(12 + k)
            assert stored["object"] == "box" and stored["sample_index"] == k
            assert np.abs(stored["depth"].astype(np.float64) - s.depth).max() <= 0.5 * DEPTH_UNIT + 1e-6
            assert np.array_equal(stored["label"], s.label) and stored["grasp_index"] == s.grasp_index
    finally:
        sampler.close()


# ---------------------------------------------------------------------- determinism, resume, corruption
def test_same_seed_gives_identical_shards_with_one_or_two_workers(built, env, tmp_path, monkeypatch):
    task, r, _ = built
    _fresh_data(env, monkeypatch, tmp_path / "two")
    r2 = build_dataset(task, workers=2)
    assert not r2.planned
    assert r2.path != r.path and _shard_bytes(r2.path) == _shard_bytes(r.path)
    assert json.loads((r2.path / "manifest.json").read_text())["shards"][0]["sha256"] == r.manifest["shards"][0]["sha256"]


def test_an_interrupted_build_resumes_without_duplicating_or_changing_shards(built, env, tmp_path, monkeypatch):
    task, r, _ = built
    reference = _shard_bytes(r.path)
    _fresh_data(env, monkeypatch, tmp_path / "resume")
    part = build_dataset(task, workers=1, max_shards=2)  # "interrupted" after 2 shards
    assert not part.manifest["complete"] and part.manifest["counts"]["samples"] == 10
    assert not verify_dataset(part.path).complete
    (part.path / "shards" / ".box-0000.npz.123.tmp").write_bytes(b"half a shard")  # a killed writer's leftover
    full = build_dataset(task, workers=1)
    assert full.kept_shards == 2 and full.new_shards == 4 and full.manifest["complete"]
    assert _shard_bytes(full.path) == reference
    assert not list((full.path / "shards").glob(".*.tmp"))
    # a deleted shard is made again, identical; the others are kept
    (full.path / "shards" / "box-0001.npz").unlink()
    again = build_dataset(task, workers=1)
    assert again.new_shards == 1 and again.kept_shards == 5 and _shard_bytes(again.path) == reference
    # a shard on disk that the manifest does not list (killed between the shard and the manifest) is adopted
    m = json.loads((again.path / "manifest.json").read_text())
    m["shards"] = m["shards"][:-1]
    (again.path / "manifest.json").write_text(json.dumps(m))
    adopted = build_dataset(task, workers=1)
    assert adopted.new_shards == 0 and adopted.kept_shards == 6 and adopted.manifest["counts"]["samples"] == 24


def test_a_corrupted_shard_is_reported_by_name_and_rebuilt(built, env, tmp_path, monkeypatch):
    task, r, _ = built
    folder = tmp_path / "copy"
    shutil.copytree(r.path, folder, ignore=shutil.ignore_patterns(".lock"))
    victim = folder / "shards" / "ball-0001.npz"
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    rep = verify_dataset(folder)
    assert not rep.ok and [p[0] for p in rep.problems] == ["shards/ball-0001.npz"]
    cli = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "verify", str(folder)], capture_output=True,
                         text=True, timeout=120)
    assert cli.returncode == 1 and "ball-0001.npz" in cli.stdout
    with pytest.raises(DatasetError, match="ball-0001"):
        read_shard(victim)
    # a rebuild over the corrupted folder rewrites exactly that shard
    _fresh_data(env, monkeypatch, tmp_path / "d")
    target = dataset_dir(task)
    target.parent.mkdir(parents=True)
    shutil.copytree(folder, target)
    fixed = build_dataset(task, workers=1)
    assert fixed.rewritten == ["ball-0001.npz"] and fixed.new_shards == 1
    assert _shard_bytes(target) == _shard_bytes(r.path) and verify_dataset(target).ok


# ---------------------------------------------------------------------- bad views are redrawn, not stored
def test_views_outside_the_image_are_redrawn_and_counted_never_stored(env):
    task = _task(env, "wide", n=6, shard=6, extra='lateral = "box"\nlateral_max = 0.4')
    r = build_dataset(task, workers=1)
    red = r.manifest["redraws"]
    assert red["empty"] > 0 and red["border"] > 0  # objects beside the view, or cut by its border
    assert sum(r.manifest["objects"][o]["redraws"]["empty"] for o in ("ball", "box")) == red["empty"]
    ds = Dataset(r.path)
    for si in range(len(ds.shards)):
        A = ds.load_shard(si)
        assert A["redraws"].sum(axis=0).tolist() == [r.manifest["shards"][si]["redraws"][k] for k in REDRAW_REASONS]
        for d in A["depth"]:
            m = d > 0
            assert m.sum() >= task.config["dataset"]["min_pixels"]
            assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())


def test_an_object_that_never_fits_raises_after_max_redraws(env):
    geom = ObjectGeometry.load("box")
    cam = PinholeCamera(64, 64, math.radians(4.0))  # a 3 cm wide view at 0.42 m: the box never fits
    cfg = SampleConfig(max_redraws=30)
    T, z = sample_object_pose(np.random.default_rng(0), geom, cam, cfg)
    assert T is None and 0.37 <= z <= 0.47
    s = ObjectSampler(geom, read_db(db_path(HAND, "box")).poses, cam, cfg)
    try:
        with pytest.raises(DatasetError, match=r"box: sample 0: no valid view in 30 draws.*'no_fit': 30"):
            s.sample(0)
    finally:
        s.close()


def test_in_view_placement_keeps_the_whole_projected_mesh_inside_the_margin(env):
    geom = ObjectGeometry.load("box")
    cam = PinholeCamera(96, 96)
    cfg = SampleConfig(margin_px=3)
    rng = np.random.default_rng(5)
    for _ in range(200):
        T, z = sample_object_pose(rng, geom, cam, cfg)
        assert T is not None and 0.37 <= z <= 0.47
        uv = cam.project((geom.vertices @ T[:3, :3].T) + T[:3, 3])
        assert uv.min() >= 3 - 1e-9 and uv.max() <= 93 + 1e-9
    # the interval is tight: its ends put a vertex exactly on the margin
    P = geom.hull @ random_rotation(rng).T
    lo, hi = lateral_interval(P, 0.42, cam, 3, 0)
    u = cam.project(P + [lo, 0.0, 0.42])[:, 0]
    assert u.min() == pytest.approx(3.0)


def test_rotations_are_uniform_and_penalties_are_the_papers():
    rng = np.random.default_rng(0)
    Rs = np.stack([random_rotation(rng) for _ in range(4000)])
    assert np.abs(Rs.mean(axis=0)).max() < 0.03  # E[R] = 0 under the Haar measure
    ang = rotation_angles(Rs, np.eye(3))
    # angle density of a uniform rotation: (1 − cos a)/π → P(a < π/2) = (π/2 − 1)/π
    assert np.mean(ang < np.pi / 2) == pytest.approx((np.pi / 2 - 1) / np.pi, abs=0.02)
    phi = make_pose(np.eye(3), [0, 0, 0.42])
    T = np.stack([make_pose(rotation_about([0, 1, 0], np.pi / 16), [0, 0, 0.42]), make_pose(np.eye(3), [0.04, 0, 0.42])])
    assert grasp_penalties(T, phi, 0.04, np.pi / 16) == pytest.approx([1.0, 1.0])


# ---------------------------------------------------------------------- reader
def test_batches_visit_every_sample_once_shuffled_and_reproducibly(built):
    task, r, _ = built
    ds = Dataset(r.path)
    assert len(ds) == 24
    batches = list(ds.batches(7, seed=1, epoch=0, pool_shards=2))
    assert [len(b.label) for b in batches] == [7, 7, 7, 3]
    b = batches[0]
    assert b.depth.shape == (7, 96, 96, 1) and b.depth.dtype == np.float32 and b.label.dtype == np.float32
    seen = [(o, i) for b in batches for o, i in zip(b.meta["object"], b.meta["sample_index"])]
    assert sorted(seen) == sorted((o, i) for o in ("ball", "box") for i in range(12))
    again = [(o, i) for b in ds.batches(7, seed=1, epoch=0, pool_shards=2) for o, i in zip(b.meta["object"], b.meta["sample_index"])]
    other = [(o, i) for b in ds.batches(7, seed=1, epoch=1, pool_shards=2) for o, i in zip(b.meta["object"], b.meta["sample_index"])]
    assert again == seen and other != seen
    # batch contents are the stored samples
    k = 0
    one = ds.get(0)  # manifest order: ball 0 first
    for b in batches:
        for j in range(len(b.label)):
            if b.meta["object"][j] == "ball" and b.meta["sample_index"][j] == 0:
                assert np.array_equal(b.depth[j, ..., 0], one["depth"])
                assert np.allclose(b.label[j], one["label"].astype(np.float32))
                k += 1
    assert k == 1
    assert sum(len(b.label) for b in ds.batches(7, drop_last=True)) == 21
    assert {o for b in ds.batches(5, objects=["box"]) for o in b.meta["object"]} == {"box"}


# ---------------------------------------------------------------------- grasp databases
def test_a_missing_grasp_database_is_named_with_the_command_to_run(env):
    db = db_path(HAND, "box")
    saved = db.read_bytes()
    db.unlink()
    try:
        task = _task(env, "nodb", n=2, shard=2)
        with pytest.raises(DatasetError, match=r"no grasp database for box .*python -m graspbench plan --objects box"):
            build_dataset(task, workers=1, plan_missing=False)
    finally:
        db.write_bytes(saved)


def test_a_grasp_database_changed_after_the_shards_were_written_is_an_error(built, env, tmp_path, monkeypatch):
    task, r, _ = built
    _fresh_data(env, monkeypatch, tmp_path / "changed")
    build_dataset(task, workers=1, max_shards=1)
    db = read_db(db_path(HAND, "ball"))
    db.arrays["poses"] = db.arrays["poses"][::-1].copy()
    write_db(db, db_path(HAND, "ball"))
    with pytest.raises(DatasetError, match="grasp database of ball .* changed"):
        build_dataset(task, workers=1)


# ---------------------------------------------------------------------- CLI
def test_cli_build_info_show(env, tmp_path):
    out_png = tmp_path / "s.png"
    r = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "build", "--task", "t", "--workers", "1",
                        "--samples-per-object", "3"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    folder = r.stdout.strip().splitlines()[-1]
    assert os.path.isdir(folder) and folder.startswith(str(env["data"] / "datasets" / "t-"))
    assert "samples/s" in r.stderr and "render backend" in r.stderr
    info = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "info", folder, "--json"], capture_output=True,
                          text=True, timeout=120)
    assert info.returncode == 0 and json.loads(info.stdout)["samples"] == 6
    show = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "show", folder, "--index", "4", "--out",
                           str(out_png)], capture_output=True, text=True, timeout=120)
    assert show.returncode == 0, show.stderr
    import matplotlib.image

    img = matplotlib.image.imread(out_png)
    assert img.shape[0] > 300 and np.std(img[..., :3]) > 0.05
    bad = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "build", "--task", "nosuchtask"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "nosuchtask" in bad.stderr


def test_build_falls_back_to_osmesa_when_egl_fails_and_says_so(built, env, tmp_path):
    from graspbench.render import probe_backend

    if not probe_backend("osmesa")[0]:
        pytest.skip("OSMesa is not installed here")
    task, r, _ = built
    data = shutil.copytree(env["data"] / "grasps", tmp_path / "data" / "grasps", ignore=shutil.ignore_patterns(".lock"))
    # an EGL device that does not exist: EGL cannot make a context, OSMesa can
    run_env = dict(os.environ, GRASPBENCH_DATA=str(data.parent), MUJOCO_GL="egl", MUJOCO_EGL_DEVICE_ID="99")
    cli = subprocess.run([sys.executable, "-m", "graspbench", "dataset", "build", "--task", "t", "--workers", "1"],
                         capture_output=True, text=True, timeout=300, env=run_env)
    assert cli.returncode == 0, cli.stderr
    assert "render backend osmesa" in cli.stderr
    folder = cli.stdout.strip().splitlines()[-1]
    assert json.loads((Path(folder) / "manifest.json").read_text())["render_backend"] == "osmesa"
    # both are Mesa's llvmpipe: the same bytes
    assert _shard_bytes(Path(folder)) == _shard_bytes(r.path)


# ---------------------------------------------------------------------- task files
def test_shipped_task_files_load(monkeypatch):
    monkeypatch.delenv("GRASPBENCH_ASSETS")
    monkeypatch.delenv("GRASPBENCH_TASKS")
    from graspbench.objects import eval_set, train_set

    t = load_task("table1")
    c = t.config
    assert c["hand"] == "armar3_right" and (c["camera"]["width"], c["camera"]["height"]) == (200, 200)
    ds = c["dataset"]
    assert ds["samples_per_object"] == 5000 and (ds["distance"], ds["distance_spread"]) == (0.42, 0.05)
    assert ds["theta"] == 0.04 and ds["omega"] == pytest.approx(np.pi / 16)
    assert len(c["objects"]["train"]) == 19 and set(c["objects"]["train"]) <= {s.name for s in train_set()}
    assert c["objects"]["eval"] == [s.name for s in eval_set()]
    assert c["planner"]["grasps"] == 250 and c["evaluation"]["samples_per_object"] == 256
    assert c["evaluation"]["perturbations"] == 300
    s = load_task("smoke")
    assert len(s.config["objects"]["train"]) == 3 and s.config["planner"]["grasps"] == 20
    assert s.config["dataset"]["samples_per_object"] * 3 <= 200


def test_task_validation_errors_name_the_file(env):
    def bad(text, match):
        p = env["tasks"] / "bad.toml"
        p.write_text(text)
        with pytest.raises(TaskError, match=match) as exc:
            load_task("bad")
        assert "bad.toml" in str(exc.value)

    bad('name = "bad"\n[dataset]\nsamples_per_objet = 3\n', r"unknown key 'samples_per_objet'.*samples_per_object")
    bad('name = "bad"\n[datset]\n', r"unknown key or section 'datset'.*dataset")
    bad('name = "bad"\n[camera]\nfovy_deg = 50.0\nfocal_px = 100.0\n', "not both")
    bad('name = "bad"\n[camera]\nwidth = 9.5\n', "width: expected an integer")
    bad('name = "other"\n', "must equal the file name")
    bad('name = "bad"\n[objects]\ntrain = ["bal"]\n', "no object named 'bal'")
    bad('name = "bad"\n[planner]\ngrasp = 3\n', "unknown key 'grasp'")
    bad('name = "bad"\n[dataset.phi]\nxyz = [0, 0]\n', "3 finite numbers")
    bad('name = "bad"\nmodel = 3\n', r"\[model\] must be a table")
    bad('name = "bad"\n[dataset\n', "not valid TOML")


def test_task_hash_is_canonical_and_stage_hashes_ignore_other_stages(env):
    a = _task(env, "h1", n=12, shard=5)
    b = _task(env, "h1", n=12, shard=5, extra="distance = 0.42\ntheta = 4e-2")  # defaults spelled out
    assert a.hash == b.hash
    c = _task(env, "h1", n=13, shard=5)
    assert c.hash != a.hash and c.stage_hash("dataset") != a.stage_hash("dataset")
    (env["tasks"] / "h1.toml").write_text(TASK.format(name="h1", n=12, shard=5, extra="").replace('"goes here"', '"else"'))
    d = load_task("h1")
    assert d.hash != a.hash and d.stage_hash("dataset") == a.stage_hash("dataset")
    e = a.with_overrides(dataset={"samples_per_object": 13})
    assert e.stage_hash("dataset") == c.stage_hash("dataset")
