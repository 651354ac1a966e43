"""The analytic planner and the grasp database: real MuJoCo, real (procedural) objects, no mocks.

Objects live in a temporary asset folder (the repository's hands linked in, a 70 mm ball, a 55 mm cube
and a 40 cm box the hand cannot hold), so the tests do not depend on the shipped object registry.
"""

import json
import shutil

import numpy as np
import pytest
from conftest import PROCEDURAL_OBJECT_TOML, make_private_assets

from graspbench.evaluation import evaluate_grasp
from graspbench.grasp_db import (
    FORMAT_VERSION,
    GraspDatabase,
    GraspDatabaseError,
    approach_coverage,
    db_path,
    read_db,
    read_summary,
    summary_path,
    write_db,
)
from graspbench.planner import (
    PRESETS,
    GraspPlanner,
    PlannerConfig,
    PlannerError,
    attempt_rng,
    get_config,
    plan_objects,
)

HAND = "armar3_right"

OBJECTS = {
    "ball": ("sphere", "radius = 0.035"),
    "cube": ("box", "size = [0.055, 0.055, 0.055]"),
    "big_box": ("box", "size = [0.4, 0.4, 0.4]"),
}


@pytest.fixture(scope="module", autouse=True)
def assets(tmp_path_factory):
    """A private asset folder and cache for the whole module (the OWS of each object is computed once)."""
    root = tmp_path_factory.mktemp("assets")
    make_private_assets(root, OBJECTS)
    mp = pytest.MonkeyPatch()
    mp.setenv("GRASPBENCH_ASSETS", str(root))
    mp.setenv("GRASPBENCH_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield root
    mp.undo()


@pytest.fixture
def data(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPBENCH_DATA", str(tmp_path / "data"))
    return tmp_path / "data"


@pytest.fixture(scope="module")
def planners(assets):
    """Planners by (object, preset), built once."""
    cache = {}

    def get(obj, preset="default"):
        if (obj, preset) not in cache:
            base = next((p for (o, _), p in cache.items() if o == obj), None)
            cfg = get_config(preset)
            if base is None:
                cache[obj, preset] = GraspPlanner.from_names(HAND, obj, cfg)
            else:
                cache[obj, preset] = GraspPlanner(base.hand, base.asset, cfg, scene=base.scene, scorer=base.scorer)
        return cache[obj, preset]

    return get


# ---------------------------------------------------------------------- configuration
def test_config_round_trips_through_json_and_rejects_bad_values():
    for name, cfg in PRESETS.items():
        back = PlannerConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert back == cfg and back.name == name
    simox = PRESETS["simox"]
    assert (simox.sampling, simox.roll, simox.palm_contacts) == ("simox", "simox", True)
    assert (simox.retreat_step, simox.max_retreat, simox.palm_contact_distance) == (0.001, 1.0, 0.003)
    assert (simox.low_contact_retries, simox.low_contact_step, simox.min_quality) == (10, 0.005, None)
    # acceptance under the hand's own protocol (hand.toml; ARMAR-III: Simox's, as the paper)
    assert simox.protocol == "hand" and simox.require_force_closure and simox.preshape is None
    from graspbench.hands import load_hand
    from graspbench.planner import resolve_config

    assert resolve_config(simox, load_hand(HAND)).protocol == "simox"
    assert resolve_config(simox, load_hand(HAND)).min_quality == 0.01
    assert PlannerConfig() == PRESETS["default"]
    # budgets do not change which grasps are found: they are not part of the behaviour
    assert get_config("default", grasps=7, max_attempts=9).behaviour() == PRESETS["default"].behaviour()
    with pytest.raises(PlannerError, match="sampling"):
        PlannerConfig(sampling="volume")
    with pytest.raises(PlannerError, match="unknown field"):
        PlannerConfig.from_dict({"grasps": 3, "speed": 2})
    with pytest.raises(PlannerError, match="preset"):
        get_config("fast")


def test_attempt_streams_do_not_depend_on_order(planners):
    a = attempt_rng(0, "cube", 5).random(4)
    assert np.array_equal(a, attempt_rng(0, "cube", 5).random(4))
    assert not np.array_equal(a, attempt_rng(0, "cube", 6).random(4))
    assert not np.array_equal(a, attempt_rng(0, "ball", 5).random(4))
    assert not np.array_equal(a, attempt_rng(1, "cube", 5).random(4))
    p = planners("cube")
    forward = p.run(3, 0, 6)
    backward = [p.attempt(3, k) for k in reversed(range(6))][::-1]
    for x, y in zip(forward, backward):
        assert x.outcome == y.outcome
        if x.grasp is not None:
            assert np.array_equal(x.grasp["poses"], y.grasp["poses"])
            assert np.array_equal(x.grasp["joints"], y.grasp["joints"])


@pytest.mark.parametrize("sampling", ["area", "simox"])
def test_surface_samples_lie_on_the_cube_with_outward_normals(planners, sampling):
    p = planners("cube")
    cfg = get_config("default", sampling=sampling)
    q = GraspPlanner(p.hand, p.asset, cfg, scene=p.scene, scorer=p.scorer)
    rng = np.random.default_rng(0)
    lo, hi = p.asset.bounds
    centre = (lo + hi) / 2
    X = []
    for _ in range(2000):
        x, n = q.sample_surface(rng)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        # on the face the normal points out of: |x - centre| along n is the half size
        assert (x - centre) @ n == pytest.approx(0.0275, abs=1e-9)
        assert np.all(x >= lo - 1e-9) and np.all(x <= hi + 1e-9)
        X.append(x)
    # barycentric weights of the samples in their triangles: uniform gives 1/3 each on average,
    # Simox's b0 = U, b1 = (1 - b0) U gives 1/2, 1/4, 1/4
    import trimesh

    mesh = p.asset.mesh
    _, _, tri = trimesh.proximity.closest_point(mesh, np.array(X))
    b = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], np.array(X)).mean(axis=0)
    expected = [1 / 3, 1 / 3, 1 / 3] if sampling == "area" else [0.5, 0.25, 0.25]
    assert np.allclose(b, expected, atol=0.03), b


# ---------------------------------------------------------------------- grasps are what they claim
@pytest.mark.parametrize("obj,preset,n", [("ball", "default", 8), ("cube", "default", 8), ("cube", "simox", 8)])
def test_accepted_grasps_are_force_closure_again_and_free_before_closing(planners, obj, preset, n):
    p = planners(obj, preset)
    results = [p.attempt(0, k) for k in range(60)]
    grasps = [r.grasp for r in results if r.grasp is not None][:n]
    assert len(grasps) == n, [r.outcome for r in results]
    db = GraspDatabase.from_grasps({"hand": HAND, "object": obj, "seed": 0, "config": p.config.to_dict(),
                                    "link_names": p.link_names, "joint_names": list(p.hand.joint_names)}, grasps)
    palm = set(p.hand.static_links)
    for i in range(len(db)):
        T, pre = db.poses[i], db.preshape_of(i)
        p.scene.set_joints(p.hand.preshape_vector(pre))
        p.scene.set_gcp_pose(T)
        assert p.scene.hand_object_collisions(include_static=True) == []  # free before closing
        assert db.arrays["force_closure"][i] and db.arrays["quality"][i] >= p.config.min_quality
        links = {c.link for c in db.contacts(i)}
        if not (links & palm):  # finger contacts only: evaluate_grasp sees exactly what the planner saw
            e = evaluate_grasp(p.scene, p.scorer, T, pre)
            assert e.force_closure, e.reason
            assert np.allclose(e.closing.q, db.arrays["joints"][i])
            assert e.quality == pytest.approx(db.arrays["quality"][i], rel=1e-9)
        closing, contacts, score = p.replay(T, pre)  # the planner's own policy (palm contacts if configured)
        assert not closing.initial_collision and score["force_closure"]
        assert score["quality"] == pytest.approx(db.arrays["quality"][i], rel=1e-9)
    if not p.config.palm_contacts:
        assert all(not ({c.link for c in db.contacts(i)} & palm) for i in range(len(db)))


# ---------------------------------------------------------------------- the database
def test_database_round_trips_and_summary_carries_the_checksum(planners, tmp_path):
    p = planners("cube")
    grasps = [r.grasp for r in p.run(0, 0, 20) if r.grasp is not None]
    meta = {"hand": HAND, "object": "cube", "seed": 0, "config": p.config.to_dict(), "link_names": p.link_names,
            "joint_names": list(p.hand.joint_names), "attempts_done": 20, "outcomes": {"accepted": len(grasps)}}
    db = GraspDatabase.from_grasps(meta, grasps)
    path = write_db(db, tmp_path / "cube.npz")
    back = read_db(path)
    assert back.equals(db) and len(back) == len(grasps) > 0
    assert back.meta["attempts_done"] == 20 and back.meta["link_names"] == p.link_names
    assert back.arrays["poses"].shape == (len(grasps), 4, 4)
    assert back.arrays["joints"].shape == (len(grasps), len(p.hand.joints))
    c = back.arrays["contact_count"]
    assert back.arrays["contact_link"].shape[1] == c.max()
    for i, g in enumerate(grasps):  # padding: -1 links beyond each grasp's count
        assert np.all(back.arrays["contact_link"][i, c[i]:] == -1)
        assert np.array_equal(back.arrays["contact_points"][i, :c[i]], g["contact_points"])
    assert GraspDatabase.from_grasps(meta, back.grasp_dicts()).equals(back)
    s = read_summary(path)
    assert s["payload_sha256"] == back.payload_sha256 and s["format_version"] == FORMAT_VERSION
    assert s["accepted"] == len(grasps) and s["attempts"] == 20
    with np.load(path) as z:  # plain numpy reads it, no pickle
        assert z["poses"].shape == (len(grasps), 4, 4) and int(z["format_version"]) == FORMAT_VERSION


def test_interrupted_and_resumed_runs_equal_one_run_and_workers_do_not_matter(assets, data, monkeypatch):
    cfg = get_config("default", grasps=12)
    [full] = plan_objects(["cube"], hand=HAND, config=cfg, seed=4, workers=1)
    assert full.status == "complete" and full.accepted == 12
    reference = read_db(db_path(HAND, "cube"))
    attempts = full.attempts

    # 1. a small attempt budget, then a larger one
    monkeypatch.setenv("GRASPBENCH_DATA", str(data.parent / "budget"))
    [first] = plan_objects(["cube"], hand=HAND, config=cfg.with_(max_attempts=5), seed=4, workers=1)
    assert first.status == "budget" and first.attempts == 5 and first.accepted < 12
    assert "stopped after 5 attempts" in first.message
    [second] = plan_objects(["cube"], hand=HAND, config=cfg, seed=4, workers=1)
    assert second.new_attempts == attempts - 5 and second.accepted == 12
    assert read_db(db_path(HAND, "cube")).equals(reference)

    # 2. a run killed mid-way (Ctrl-C after the first batch): what was committed is kept
    monkeypatch.setenv("GRASPBENCH_DATA", str(data.parent / "killed"))
    batches = []

    def interrupt(event):
        if event.kind == "batch":
            batches.append(event.attempts)
            if len(batches) == 1:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        plan_objects(["cube"], hand=HAND, config=cfg, seed=4, workers=1, progress=interrupt)
    partial = read_db(db_path(HAND, "cube"))
    assert partial.meta["status"] == "partial" and 0 < partial.meta["attempts_done"] < attempts
    [resumed] = plan_objects(["cube"], hand=HAND, config=cfg, seed=4, workers=1)
    assert resumed.new_attempts == attempts - partial.meta["attempts_done"]
    assert read_db(db_path(HAND, "cube")).equals(reference)
    # a finished database is not touched again
    [again] = plan_objects(["cube"], hand=HAND, config=cfg, seed=4, workers=1)
    assert again.status == "skipped" and again.new_attempts == 0

    # 3. two worker processes, two objects at once
    monkeypatch.setenv("GRASPBENCH_DATA", str(data.parent / "two"))
    results = plan_objects(["cube", "ball"], hand=HAND, config=cfg, seed=4, workers=2)
    assert [r.status for r in results] == ["complete", "complete"]
    assert read_db(db_path(HAND, "cube")).equals(reference)
    [ball1] = plan_objects(["ball"], hand=HAND, config=cfg, seed=4, workers=1, force=True)
    assert ball1.accepted == 12


def test_another_seed_or_config_is_refused_without_force(assets, data):
    cfg = get_config("default", grasps=4)
    plan_objects(["cube"], hand=HAND, config=cfg, seed=0, workers=1)
    with pytest.raises(GraspDatabaseError, match="seed 0.*--force"):
        plan_objects(["cube"], hand=HAND, config=cfg, seed=1, workers=1)
    with pytest.raises(GraspDatabaseError, match="sampling.*--force"):
        plan_objects(["cube"], hand=HAND, config=get_config("simox", grasps=4), seed=0, workers=1)
    [r] = plan_objects(["cube"], hand=HAND, config=cfg, seed=1, workers=1, force=True)
    assert r.status == "complete" and read_db(db_path(HAND, "cube")).meta["seed"] == 1


def test_a_database_scored_on_the_hulls_is_refused_without_force(assets, data):
    """Databases written before quality moved to the surface mesh carry no quality_mesh: not resumed."""
    from graspbench.grasp_db import write_db

    cfg = get_config("default", grasps=4)
    plan_objects(["cube"], hand=HAND, config=cfg, seed=0, workers=1, force=True)
    db = read_db(db_path(HAND, "cube"))
    assert db.meta["quality_mesh"] == "surface"
    del db.meta["quality_mesh"]
    write_db(db, db_path(HAND, "cube"))
    with pytest.raises(GraspDatabaseError, match="'hulls' mesh.*'surface' mesh.*--force"):
        plan_objects(["cube"], hand=HAND, config=cfg.with_(grasps=6), seed=0, workers=1)
    [r] = plan_objects(["cube"], hand=HAND, config=cfg, seed=0, workers=1, force=True)
    assert r.status == "complete" and read_db(db_path(HAND, "cube")).meta["quality_mesh"] == "surface"


def test_a_changed_mesh_is_refused_without_force(assets, data):
    folder = assets / "objects" / "box_changing"
    folder.mkdir()
    toml = PROCEDURAL_OBJECT_TOML.format(name="box_changing", shape="box", params="size = [0.05, 0.06, 0.07]")
    (folder / "object.toml").write_text(toml)
    cfg = get_config("default", grasps=4)
    try:
        plan_objects(["box_changing"], hand=HAND, config=cfg, seed=0, workers=1)
        before = db_path(HAND, "box_changing").read_bytes()
        (folder / "object.toml").write_text(toml.replace("0.07", "0.08"))
        [r] = plan_objects(["box_changing"], hand=HAND, config=cfg.with_(grasps=8), seed=0, workers=1)
        assert r.status == "failed" and "another mesh" in r.message and "--force" in r.message
        assert db_path(HAND, "box_changing").read_bytes() == before
        [r] = plan_objects(["box_changing"], hand=HAND, config=cfg.with_(grasps=8), seed=0, workers=1, force=True)
        assert r.status == "complete" and "replaced" in r.message
        db = read_db(db_path(HAND, "box_changing"))
        assert len(db) == 8 and r.new_attempts == r.attempts  # planned again from attempt 0
    finally:
        shutil.rmtree(folder)


def test_approach_directions_on_a_sphere_cover_the_sphere(assets, data):
    [r] = plan_objects(["ball"], hand=HAND, config=get_config("default", grasps=30), seed=0, workers=1)
    db = read_db(db_path(HAND, "ball"))
    assert len(db) == 30 and r.acceptance_rate > 0.5
    cov = approach_coverage(db.approach_directions)
    assert all(v > 0 for v in cov["hemispheres"].values()), cov["hemispheres"]
    assert cov["share"] > 0.4  # 30 directions in 42 cells; uniform would fill ~50 %
    # the approach direction is the GCP's approach axis, into the object
    A = np.einsum("nij,j->ni", db.poses[:, :3, :3], np.array([0.0, 0.0, 1.0]))  # ARMAR-III: GCP z
    assert np.allclose(A, db.approach_directions, atol=1e-9)
    assert read_summary(db.path)["coverage"]["share"] == pytest.approx(cov["share"])


# ---------------------------------------------------------------------- damage and hopeless objects
def test_corrupt_or_truncated_database_is_reported_and_kept(assets, data, capsys):
    from graspbench.cli import main

    cfg = get_config("default", grasps=6)
    plan_objects(["cube"], hand=HAND, config=cfg, seed=0, workers=1)
    path = db_path(HAND, "cube")
    good = path.read_bytes()

    path.write_bytes(good[: len(good) // 2])  # truncated
    with pytest.raises(GraspDatabaseError, match=str(path)) as exc:
        read_db(path)
    assert "--force" in str(exc.value)
    with pytest.raises(GraspDatabaseError, match=str(path)):
        plan_objects(["cube"], hand=HAND, config=cfg.with_(grasps=10), seed=0, workers=1)
    assert path.read_bytes() == good[: len(good) // 2]  # not overwritten
    assert main(["plan", "--objects", "cube", "--grasps", "10", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "--force" in err

    # a changed array (valid zip, wrong content) fails the checksum
    path.write_bytes(good)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["quality"] = arrays["quality"] + 1.0
    np.savez_compressed(path, **arrays)
    with pytest.raises(GraspDatabaseError, match="checksum"):
        read_db(path)
    assert main(["grasps", "list"]) == 1
    assert "CORRUPT" in capsys.readouterr().out

    # --force replaces it
    [r] = plan_objects(["cube"], hand=HAND, config=cfg, seed=0, workers=1, force=True)
    assert r.status == "complete" and "replaced" in r.message and len(read_db(path)) == 6


def test_object_too_large_for_the_hand_stops_with_a_clear_line(assets, data):
    cfg = get_config("default", grasps=5, give_up_after=40)
    [r] = plan_objects(["big_box"], hand=HAND, config=cfg, seed=0, workers=1)
    assert r.status == "gave_up" and r.accepted == 0 and r.attempts == 40
    assert "0 accepted" in r.message and "likely too large for the hand" in r.message
    s = read_summary(db_path(HAND, "big_box"))
    assert s["accepted"] == 0 and s["message"] == r.message and s["status"] == "gave_up"
    [again] = plan_objects(["big_box"], hand=HAND, config=cfg, seed=0, workers=1)
    assert again.status == "skipped" and again.new_attempts == 0
    # a timeout also ends it, with what was found
    [t] = plan_objects(["big_box"], hand=HAND, config=cfg.with_(give_up_after=0, timeout=0.3), seed=0, workers=1)
    assert t.status == "timeout" and "timeout" in t.message and t.attempts > 40


def test_cli_plan_list_show(assets, data, tmp_path, capsys):
    from graspbench.cli import main

    assert main(["plan", "--objects", "cube", "--grasps", "5", "--workers", "1", "--seed", "2"]) == 0
    out = capsys.readouterr()
    assert "cube" in out.out and "accept %" in out.out and "coverage %" in out.out
    assert "cube" in out.err and "grasps" in out.err  # progress on stderr
    assert main(["grasps", "list"]) == 0
    out = capsys.readouterr().out
    assert "cube" in out and str(summary_path(db_path(HAND, "cube"))) in out
    png = tmp_path / "cube.png"
    assert main(["grasps", "show", "cube", "--out", str(png), "--examples", "1"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    assert main(["plan", "--objects", "no_such_thing", "--workers", "1"]) == 2
    assert "no_such_thing" in capsys.readouterr().err
