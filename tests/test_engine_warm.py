"""The closing engine's cross-copy warm start (`graspbench.sim.warm`) against its reference.

The displaced copies of a grasp (as `evaluate_robustness` draws them: the simox protocol's pose
perturbations about the contact centroid) closed with `warm=` the nominal pose must equal the naive
loop copy by copy (joints, initial collision, touching links, contacts) on every shipped hand, and
equal the engine without warm start field by field. The displacement bound the certificates rest on
is checked on recorded cases: it bounds every hull point's motion and the change of every hand-object
distance (`mj_geomDistance`) at the same joints.
"""

import mujoco
import numpy as np
import pytest
import trimesh

from graspbench import paths
from graspbench.hands import load_hand
from graspbench.quality.perturbation import perturbation_matrices, sample_pose_perturbations
from graspbench.sim import HandScene, close_hand
from graspbench.sim import warm as ws
from graspbench.sim.approach import surface_approach
from graspbench.sim.engine import ClosingEngine
from graspbench.sim.scene import convex_parts_object
from graspbench.transforms import invert

_NORMAL_TOL = 1e-14  # unit normals: the kernel's sqrt vs numpy's norm (as tests/test_engine.py)
_BOUND_TOL = 1e-12  # m: rounding of the recorded distances and poses against the displacement bound
_COPIES = 50  # displaced copies per grasp
_GRASPS = 3  # touching grasps per hand and object

HANDS = sorted(p.name for p in paths.hands_dir().iterdir() if (p / "hand.toml").is_file())


def _objects():
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)
    return {"box": [box], "cylinder": [cyl]}


OBJECTS = _objects()
_SEEDS = {"box": 11, "cylinder": 29}  # fixed seeds (never hash())


def _grasps(scene, parts, n, seed):
    """`n` surface approaches whose closing touches the object, with their contact centroids."""
    whole = trimesh.util.concatenate(parts)
    rng = np.random.default_rng(seed)
    out, tries = [], 0
    q_open = np.zeros(len(scene.hand.joints))  # as benchmarks/bench_closing.py: the approach of the open hand
    while len(out) < n and tries < 1000:
        tries += 1
        pts, faces = trimesh.sample.sample_surface(whole, 1, seed=int(rng.integers(2**31)))
        T, _ = surface_approach(scene, pts[0], whole.face_normals[faces[0]], rng.uniform(0, 2 * np.pi), q=q_open)
        if T is None:
            continue
        scene.set_gcp_pose(T)
        c = close_hand(scene)
        if c.contacts:
            out.append((T, np.mean([x.point for x in c.contacts], axis=0)))
    assert len(out) == n, f"{scene.hand.name}: only {len(out)} touching grasps"
    return out


def _copies(T, centre, n, seed):
    """`evaluate_robustness`'s displaced GCP poses `(n, 4, 4)` of grasp `T`."""
    deltas = sample_pose_perturbations(n, np.random.default_rng(seed), 0.010, np.radians(5.0), True)
    P = perturbation_matrices(deltas, centre)
    return np.array([invert(P[i]) @ T for i in range(n)])


def _assert_same(a, b, where):
    assert a.initial_collision == b.initial_collision, where
    assert a.colliding_links == b.colliding_links, where
    np.testing.assert_array_equal(a.q, b.q, err_msg=f"{where}: q")
    assert a.touching_links == b.touching_links, f"{where}: {sorted(a.touching_links ^ b.touching_links)}"
    for x, y in zip(a.contacts, b.contacts):
        assert x.link == y.link and x.actor == y.actor, where
        np.testing.assert_array_equal(x.point, y.point, err_msg=f"{where}: {x.link}.point")
        np.testing.assert_allclose(x.normal, y.normal, rtol=0, atol=_NORMAL_TOL, err_msg=f"{where}: {x.link}.normal")
        assert x.distance == y.distance, f"{where}: {x.link}.distance"


@pytest.mark.parametrize("obj", sorted(OBJECTS))
@pytest.mark.parametrize("hand_name", HANDS)
def test_warm_copies_equal_reference(hand_name, obj, monkeypatch):
    """50 displaced copies of 3 touching grasps: warm-started batch vs the naive loop and vs the cold batch
    (every call warm: no back-off)."""
    monkeypatch.setattr(ws, "BACKOFF", 0)
    hand = load_hand(hand_name)
    scene = HandScene(hand, convex_parts_object(obj, OBJECTS[obj]))
    eng = ClosingEngine.of(scene)
    q0 = hand.preshape_vector(None)
    for gi, (T, centre) in enumerate(_grasps(scene, OBJECTS[obj], _GRASPS, _SEEDS[obj])):
        poses = _copies(T, centre, _COPIES, seed=1000 + gi)
        cold = eng.close(poses, q0)
        warm = eng.close(poses, q0, warm=T)
        for f in cold._fields:
            if f != "queries":  # MuJoCo queries: fewer where the nominal's answers are taken
                np.testing.assert_array_equal(getattr(warm, f), getattr(cold, f), err_msg=f"{hand_name}/{obj}#{gi}: {f}")
        for i, P in enumerate(poses):
            scene.set_gcp_pose(P)
            _assert_same(eng.result(warm, i), close_hand(scene, method="naive"), f"{hand_name}/{obj}#{gi}.{i}")


def test_warm_start_is_used():
    """On the Shadow hand the copies take a certified prefix or answers from the nominal (the lever
    is not silently off), and without `warm` nothing is taken."""
    hand = load_hand("shadow_hand_right")
    scene = HandScene(hand, convex_parts_object("box", OBJECTS["box"]))
    eng = ClosingEngine.of(scene)
    q0 = hand.preshape_vector(None)
    T, centre = _grasps(scene, OBJECTS["box"], 1, _SEEDS["box"])[0]
    poses = _copies(T, centre, 20, seed=5)
    eng.close(poses, q0, warm=T)
    assert (eng.last_warm_start != -1).any() and eng.last_stats[:, 15].sum() > 0
    eng.close(poses, q0)
    assert eng.last_warm_start is None and eng.last_stats[:, 15].sum() == 0


@pytest.mark.parametrize("hand_name", HANDS)
def test_displacement_bound_bounds_points_and_distances(hand_name):
    """Recorded cases (random joints in range, simox copies of a touching grasp): every hull point of
    every hand geom moves by at most `a + b·|x − c|`, and every hand-object distance (`mj_geomDistance`)
    changes by at most `a + b·ρ` (ρ: the geom's reach about c, as the kernel computes it)."""
    hand = load_hand(hand_name)
    scene = HandScene(hand, convex_parts_object("box", OBJECTS["box"]))
    eng = ClosingEngine.of(scene)
    m, d = scene.model, scene.data
    T, centre = _grasps(scene, OBJECTS["box"], 1, _SEEDS["box"])[0]
    poses = _copies(T, centre, 10, seed=77)
    nominal = eng.root_poses(T)[0]
    roots = eng.root_poses(poses)
    c, a, b = ws.centre_and_bounds(nominal, roots, T[:3, 3])
    wrv = ws.hull_radius(eng.geom_vert_ptr, eng.geom_vert, eng.geom_rbound)
    rng = np.random.default_rng(3)
    ra = scene.root_qadr
    geoms = [int(g) for g in scene.hand_geoms]
    fromto = np.zeros(6)
    checked = 0
    for _ in range(4):
        q = eng.lo_raw + rng.uniform(size=len(eng.lo_raw)) * (eng.hi_raw - eng.lo_raw)

        def place(root):
            d.qpos[ra:ra + 7] = root
            scene.set_joints(q)
            mujoco.mj_kinematics(m, d)
            pts = {g: d.geom_xpos[g] + eng.geom_vert[eng.geom_vert_ptr[g]:eng.geom_vert_ptr[g + 1]]
                   @ d.geom_xmat[g].reshape(3, 3).T for g in geoms}
            dist = {(g, h): mujoco.mj_geomDistance(m, d, g, int(h), 0.2, fromto)
                    for g in geoms for h in scene.object_geoms}
            reach = {g: float(np.linalg.norm(d.geom_xpos[g] - c)) + wrv[g] for g in geoms}
            return pts, dist, reach

        p0, d0, r0 = place(nominal)
        for i, root in enumerate(roots):
            p1, d1, _ = place(root)
            for g in geoms:
                moved = np.linalg.norm(p1[g] - p0[g], axis=1)
                bound = a[i] + b[i] * np.linalg.norm(p0[g] - c, axis=1)
                assert (moved <= bound + _BOUND_TOL).all(), (hand_name, g, float((moved - bound).max()))
            for (g, h), x in d0.items():
                if x < 0.2 and d1[g, h] < 0.2:  # both within the distance cap
                    assert abs(d1[g, h] - x) <= a[i] + b[i] * r0[g] + _BOUND_TOL, (hand_name, g, h)
                    checked += 1
    assert checked > 0


def test_resume_ticks_pick_the_first_uncertain_iteration():
    """`resume_ticks` on a hand-made record: the first iteration whose slack does not exceed a copy's
    `a` (at its rotation column) is where it starts; a copy certified throughout replays it whole."""
    hand = load_hand("parallel_gripper")
    scene = HandScene(hand, convex_parts_object("box", OBJECTS["box"]))
    eng = ClosingEngine.of(scene)
    a, b = np.array([0.001, 0.003, 0.0005, 0.001, 0.02]), np.array([0.01, 0.01, 0.01, 0.02, 0.01])
    rec = ws.new_record(eng, np.zeros(3), a, b, 50)
    try:
        rec.wfin[:] = [1, 1, 5, 5, 0]
        col = np.searchsorted(rec.wB, 0.01)
        rec.wm[1:6, :] = np.array([0.01, 0.004, 0.002, 0.0008, 0.01])[:, None]
        rec.wm[2, -1] = -np.inf  # the largest rotation: uncertain from iteration 2 on
        start, k = ws.resume_ticks(rec, a, b)
        assert k[0] == col and rec.wB[k[3]] >= 0.02
        assert start.tolist() == [4, 3, 0, 2, -1]  # the last fails at iteration 1: from scratch
    finally:
        ws.release(rec)


def test_warm_backs_off_where_it_does_not_pay(monkeypatch):
    """Warm calls that saved on average less than `MIN_SAVED` of the nominal's steps make the next
    `BACKOFF` calls plain (`last_warm_start` None), with the same answers."""
    monkeypatch.setattr(ws, "MIN_SAVED", 1.01)  # no call can save that much
    monkeypatch.setattr(ws, "SAVED_WINDOW", 1)
    monkeypatch.setattr(ws, "BACKOFF", 2)
    hand = load_hand("parallel_gripper")
    scene = HandScene(hand, convex_parts_object("box", OBJECTS["box"]))
    eng = ClosingEngine.of(scene)
    T, centre = _grasps(scene, OBJECTS["box"], 1, _SEEDS["box"])[0]
    poses = _copies(T, centre, 10, seed=9)
    q0 = hand.preshape_vector(None)
    first = eng.close(poses, q0, warm=T)
    assert eng.last_warm_start is not None
    for _ in range(2):
        again = eng.close(poses, q0, warm=T)
        assert eng.last_warm_start is None
        np.testing.assert_array_equal(again.q, first.q)
    eng.close(poses, q0, warm=T)
    assert eng.last_warm_start is not None
