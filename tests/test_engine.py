"""The evaluation engine against its reference (the naive Simox loop), on every shipped hand.

As MJX tests itself against MuJoCo: the same recorded cases through both, compared per case and per
field. Joints, touching links and initial-collision flags must be identical; contact points come
from the same `mj_geomDistance` calls on the same poses and must be identical too; normals are
normalised by the kernel (its own square root) and may differ by rounding (`_NORMAL_TOL`).
"""

import ast
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from graspbench import paths
from graspbench.evaluation import GraspScorer, evaluate_robustness
from graspbench.hands import load_hand
from graspbench.sim import HandScene, close_hand, primitive_object
from graspbench.sim.approach import surface_approach
from graspbench.sim.engine import ClosingEngine, EngineFallbackWarning, EngineUnsupported
from graspbench.sim.scene import convex_parts_object

_NORMAL_TOL = 1e-14  # unit normals: the kernel's sqrt vs numpy's norm, a few ulps
_POINT_TOL = 0.0  # contact points: the same mj_geomDistance call on the same poses
_FK_TOL = 1e-12  # m: the kernel's forward kinematics vs mj_kinematics (rounding of the same formulas)

HANDS = sorted(p.name for p in paths.hands_dir().iterdir() if (p / "hand.toml").is_file())
# a URDF hand with mesh links (test fixture, tests/fixtures/barrett_bh8/PROVENANCE.md): its flat mesh
# faces rest exactly on the test objects' faces, where MuJoCo's midphase drops ~1e-11 m penetrations
BH8 = str(Path(__file__).parent / "fixtures" / "barrett_bh8")


def _objects():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.035)
    box = trimesh.creation.box(extents=[0.06, 0.05, 0.12])
    handle = trimesh.creation.box(extents=[0.025, 0.025, 0.25])
    head = trimesh.creation.box(extents=[0.12, 0.03, 0.03])
    head.apply_translation([0.02, 0, 0.125])
    cyl = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)
    return {"sphere_mesh": [sphere], "box_mesh": [box], "hammer": [handle, head], "cylinder": [cyl]}


OBJECTS = _objects()
# fixed per-object seeds (never hash(): it changes with PYTHONHASHSEED, so each run would test other cases)
_SEEDS = {name: 101 + 17 * i for i, name in enumerate(sorted(OBJECTS))}


def _approaches(scene, parts, n, seed):
    whole = trimesh.util.concatenate(parts)
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < n:
        pts, faces = trimesh.sample.sample_surface(whole, 1, seed=int(rng.integers(2**31)))
        T, _ = surface_approach(scene, pts[0], whole.face_normals[faces[0]], rng.uniform(0, 2 * np.pi))
        if T is not None:
            poses.append(T)
    return np.array(poses)


def _assert_same(engine_result, naive, where: str):
    assert engine_result.initial_collision == naive.initial_collision, where
    assert engine_result.colliding_links == naive.colliding_links, where
    np.testing.assert_array_equal(engine_result.q, naive.q, err_msg=f"{where}: q")
    assert engine_result.touching_links == naive.touching_links, (
        f"{where}: {sorted(engine_result.touching_links ^ naive.touching_links)}")
    for a, b in zip(engine_result.contacts, naive.contacts):
        assert a.link == b.link and a.actor == b.actor, where
        np.testing.assert_allclose(a.point, b.point, rtol=0, atol=_POINT_TOL, err_msg=f"{where}: {a.link}.point")
        np.testing.assert_allclose(a.normal, b.normal, rtol=0, atol=_NORMAL_TOL, err_msg=f"{where}: {a.link}.normal")
        assert a.distance == b.distance, f"{where}: {a.link}.distance"


@pytest.mark.parametrize("hand_name", HANDS + [BH8])
def test_kernel_kinematics_matches_mujoco(hand_name):
    from graspbench.sim.kernel_pairs import _fk

    hand = load_hand(hand_name)
    scene = HandScene(hand, primitive_object("sphere", [0.03]))
    eng = ClosingEngine.of(scene)
    m, d = scene.model, scene.data
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = eng.lo_raw + rng.uniform(size=len(eng.lo_raw)) * (eng.hi_raw - eng.lo_raw)
        scene.set_gcp_pose(np.eye(4))
        scene.set_joints(np.zeros(len(q)))
        mujoco.mj_kinematics(m, d)
        scene.set_joints(q)
        dirty = np.ones(len(eng.fk_body), dtype=bool)
        _fk(eng.fk_body, dirty, eng.body_parent, eng.body_pos, eng.body_quat, eng.body_jnt, eng.jnt_type,
            eng.jnt_axis, eng.jnt_pos, eng.jnt_qadr, eng.qpos0, eng.body_geom, eng.geom_pos, eng.geom_quat,
            d.qpos, d.xpos, d.xquat, d.xmat, d.geom_xpos, d.geom_xmat, np.empty(18))
        own_pos, own_mat = d.geom_xpos.copy(), d.geom_xmat.copy()
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(own_pos, d.geom_xpos, rtol=0, atol=_FK_TOL)
        np.testing.assert_allclose(own_mat, d.geom_xmat, rtol=0, atol=_FK_TOL)


@pytest.mark.parametrize("obj", sorted(OBJECTS))
@pytest.mark.parametrize("hand_name", HANDS + [BH8])
def test_engine_equals_reference(hand_name, obj):
    """Random surface-normal approaches (the planner's poses), engine batch vs the naive loop."""
    hand = load_hand(hand_name)
    scene = HandScene(hand, convex_parts_object(obj, OBJECTS[obj]))
    poses = _approaches(scene, OBJECTS[obj], 12, seed=_SEEDS[obj])
    # include poses that start in collision: the hand's base (its palm) moved to the object's centre
    pushed = poses[:3].copy()
    gcp_in_base = hand.site_pose_in_base(hand.gcp_site)[:3, 3]
    pushed[:, :3, 3] = trimesh.util.concatenate(OBJECTS[obj]).centroid + pushed[:, :3, :3] @ gcp_in_base
    poses = np.concatenate([poses, pushed])
    eng = ClosingEngine.of(scene)
    batch = eng.close(poses, hand.preshape_vector(None))
    for i, T in enumerate(poses):
        scene.set_gcp_pose(T)
        naive = close_hand(scene, method="naive")
        _assert_same(eng.result(batch, i), naive, f"{hand_name}/{obj}#{i}")
        scene.set_gcp_pose(T)
        _assert_same(close_hand(scene), naive, f"{hand_name}/{obj}#{i} (close_hand)")
    assert batch.initial_collision[-3:].any(), "the pushed poses should include an initial collision"


_MANY = 1500  # approaches of the one large parity case (the batch API is cheap per approach)


def test_mesh_urdf_hand_equals_reference_on_many_approaches():
    """The Barrett BH8 URDF (mesh and box links) on the two-part hammer, 1,500 planner approaches:
    the batch engine against the naive loop on every one. Before the engine applied MuJoCo's midphase
    filters (`kernel_pairs._mujoco_filters_pass`), 3 of these flagged an initial collision the reference
    does not see (a palm-side mesh face resting on the hammer's face, ~4e-11 m of collider
    penetration that `mj_collideTree`'s box tests drop)."""
    hand = load_hand(BH8)
    scene = HandScene(hand, convex_parts_object("hammer", OBJECTS["hammer"]))
    poses = _approaches(scene, OBJECTS["hammer"], _MANY, seed=_SEEDS["hammer"])
    batch = ClosingEngine.of(scene).close(poses, hand.preshape_vector(None))
    eng = ClosingEngine.of(scene)
    for i, T in enumerate(poses):
        scene.set_gcp_pose(T)
        _assert_same(eng.result(batch, i), close_hand(scene, method="naive"), f"bh8/hammer#{i}")


def _mj_collision_penetrating(scene) -> set[tuple[int, int]]:
    m, d = scene.model, scene.data
    mujoco.mj_collision(m, d)
    return {tuple(sorted(int(g) for g in d.contact.geom[k])) for k in range(d.ncon) if d.contact.dist[k] < 0}


@pytest.mark.parametrize("hand_name", [BH8, "leap_hand_right"])
def test_kernel_pair_filters_equal_mj_collision(hand_name):
    """Per geom pair of the engine (closing pairs and initial pairs): MuJoCo's filters as the kernel
    applies them, then the pair's collider, penetrate exactly where `mj_collision` reports a
    penetrating contact for that pair; at random joints and at the hammer approaches that rest on it."""
    from graspbench.sim.kernel_pairs import _collider_penetrates, _mujoco_filters_pass

    hand = load_hand(hand_name)
    scene = HandScene(hand, convex_parts_object("hammer", OBJECTS["hammer"]))
    eng = ClosingEngine.of(scene)
    m, d = scene.model, scene.data
    rows = [(r, f, fn) for r, f, fn in zip(eng.pair_i, eng.pair_f, eng.pair_fn)]
    rows += [((r[0], r[1], r[2], r[3], 0, 0, 0, r[5]), f, fn) for r, f, fn in zip(eng.init_i, eng.init_f, eng.init_fn)]
    assert len(rows) == len(eng.flt_i)
    assert (eng.flt_i[:, 0] == 1).any(), "some pair should go through MuJoCo's midphase"
    poses = _approaches(scene, OBJECTS["hammer"], 40, seed=3)
    rng = np.random.default_rng(4)
    touched = 0
    for k, T in enumerate(poses):
        scene.set_gcp_pose(T)
        q = hand.preshape_vector(None) if k % 2 else eng.lo_raw + rng.uniform(size=len(eng.lo_raw)) * (
            eng.hi_raw - eng.lo_raw)
        scene.set_joints(q)
        mujoco.mj_kinematics(m, d)
        want = _mj_collision_penetrating(scene)
        mujoco.mj_kinematics(m, d)
        for r, (ri, rf, fn) in enumerate(rows):
            passes = _mujoco_filters_pass(r, eng.flt_i, eng.flt_f, eng.flt_path, d.geom_xpos, eng.geom_rbound,
                                          eng.fn[3], eng.obb_addr, eng.obb_init)
            pen = passes and _collider_penetrates(
                fn, m._address, d._address, eng.con, eng.con.ctypes.data, ri[2], ri[3], rf[1], ri[7], eng.fn[2],
                eng.geom_size, eng.box_scratch, eng.box_scratch.ctypes.data, d.geom_xpos.ctypes.data,
                d.geom_xmat.ctypes.data, eng.con_good)
            pair = tuple(sorted((int(ri[0]), int(ri[1]))))
            assert pen == (pair in want), f"{hand_name} pose {k}: pair {pair}"
            touched += pen
    assert touched > 0, "some pair should penetrate"


def test_engine_does_not_import_the_reference():
    """imports go down the pipeline: the reference loop uses the engine, never the other way round."""
    import graspbench.sim.engine as engine_module

    tree = ast.parse(Path(engine_module.__file__).read_text())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "graspbench.sim.closing" not in names


def test_engine_equals_reference_on_the_ball_and_in_free_space():
    hand = load_hand("armar3_right")
    for obj in (primitive_object("sphere", [0.035], name="ball"), None):
        scene = HandScene(hand, obj)
        for preshape in [None, *hand.preshapes]:
            scene.set_base_pose(_translation(-np.array(hand.power_grasp_center)))
            naive = close_hand(scene, preshape, method="naive")
            scene.set_base_pose(_translation(-np.array(hand.power_grasp_center)))
            _assert_same(close_hand(scene, preshape), naive, f"ball={obj is not None} {preshape}")


def test_leap_self_collision_equals_reference():
    """The LEAP hand (71 mesh collision geoms, 1372 hand-hand geom pairs, grouped by body pair in the
    kernel) closing in free space: every joint is stopped by hand-hand contact; from the open hand
    and from random part-closed starts, engine vs the naive loop."""
    hand = load_hand("leap_hand_right")
    scene = HandScene(hand, None)
    eng = ClosingEngine.of(scene)
    assert len(eng.group_i) > 0 and (eng.group_i[:, 1] - eng.group_i[:, 0] >= 2).all()
    rng = np.random.default_rng(5)
    starts = [hand.preshape_vector(None)]
    starts += [eng.lo_raw + rng.uniform(0, 0.6, size=len(eng.lo_raw)) * (eng.hi_raw - eng.lo_raw) for _ in range(4)]
    for i, q0 in enumerate(starts):
        scene.set_base_pose(np.eye(4))
        naive = close_hand(scene, q0=q0, method="naive")
        scene.set_base_pose(np.eye(4))
        _assert_same(close_hand(scene, q0=q0), naive, f"leap free space #{i}")
        if i == 0:
            assert set(naive.stop_reason.values()) == {"contact"}, naive.stop_reason


def _translation(t):
    T = np.eye(4)
    T[:3, 3] = t
    return T


def test_robustness_engine_equals_reference():
    hand = load_hand("armar3_right")
    parts = OBJECTS["box_mesh"]
    scene = HandScene(hand, convex_parts_object("box", parts))
    whole = trimesh.util.concatenate(parts)
    scorer = GraspScorer("simox", whole.vertices, whole.faces)
    poses = _approaches(scene, parts, 3, seed=7)
    for T in poses:
        fast = evaluate_robustness(scene, scorer, T, n=30, seed=3)
        ref = evaluate_robustness(scene, scorer, T, n=30, seed=3, method="naive")
        assert fast.to_dict() == ref.to_dict()


def test_unsupported_scene_warns_and_uses_the_reference():
    """A scene outside the engine's contract (here: MuJoCo's contact override, which changes every
    pair's margin): the engine declines with a reason, `close_hand` warns once per scene and returns
    the reference's result."""
    hand = load_hand("armar3_right")
    scene = HandScene(hand, primitive_object("sphere", [0.035], name="ball"))
    scene.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_OVERRIDE
    with pytest.raises(EngineUnsupported, match="override"):
        ClosingEngine.of(scene)
    T = _translation(-np.array(hand.power_grasp_center))
    scene.set_base_pose(T)
    with pytest.warns(EngineFallbackWarning, match="armar3_right.*override"):
        r = close_hand(scene)
    scene.set_base_pose(T)
    _assert_same(r, close_hand(scene, method="naive"), "override")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene.set_base_pose(T)
        close_hand(scene)  # one warning per scene


def test_batch_contract_shapes():
    hand = load_hand("armar3_right")
    scene = HandScene(hand, convex_parts_object("hammer", OBJECTS["hammer"]))
    poses = _approaches(scene, OBJECTS["hammer"], 5, seed=2)
    eng = ClosingEngine.of(scene)
    b = eng.close(poses)
    n, nj, nl = len(poses), len(hand.joints), len(eng.links)
    assert b.q.shape == (n, nj) and b.initial_collision.shape == (n,)
    assert b.touching.shape == b.hit.shape == (n, nl) and b.contact_point.shape == (n, nl, 3)
    assert b.colliding.shape == (n, len(eng.hand_links))
    assert (b.touching <= b.hit).all()
    np.testing.assert_allclose(np.linalg.norm(b.contact_normal[b.touching], axis=1), 1.0, atol=1e-12)


def test_touching_contacts_fallback_is_the_reference():
    """A contact whose pair touches (distance <= 1e-6 m) takes MuJoCo's contact-frame normal: the
    kernel hands that closing to `HandScene.contacts_of_links`. The fallback must give the very
    contacts the reference gives (checked here on every closing of a batch, not only touching ones)."""
    hand = load_hand("armar3_right")
    scene = HandScene(hand, convex_parts_object("box", OBJECTS["box_mesh"]))
    poses = _approaches(scene, OBJECTS["box_mesh"], 6, seed=11)
    eng = ClosingEngine.of(scene)
    batch = eng.close(poses)
    np.testing.assert_array_equal(scene.joints(), batch.q[-1])  # the scene holds the last closing
    for n in range(len(poses)):  # recompute every closing's contacts by the fallback path
        if batch.initial_collision[n] or not batch.hit[n].any():
            continue
        redo = batch._replace(touching=batch.touching.copy(), contact_point=batch.contact_point.copy(),
                              contact_normal=batch.contact_normal.copy(),
                              contact_distance=batch.contact_distance.copy())
        eng._reference_contacts(redo, n, eng.root_poses(poses[n:n + 1])[0], 0.01)
        np.testing.assert_array_equal(redo.touching[n], batch.touching[n])
        k = batch.touching[n]
        np.testing.assert_array_equal(redo.contact_point[n][k], batch.contact_point[n][k])
        np.testing.assert_allclose(redo.contact_normal[n][k], batch.contact_normal[n][k], rtol=0, atol=_NORMAL_TOL)
        np.testing.assert_array_equal(redo.contact_distance[n][k], batch.contact_distance[n][k])


def test_exact_support_of_round_geoms_bounds_their_surface():
    """The plane bound's support function of spheres, capsules, cylinders (the Shadow Hand's finger
    geoms) and ellipsoids: never below the largest projection of points on the geom's surface (it
    must bound the geom), and within 1e-3 of it relative to the geom's size (it is that maximum, up
    to the sampling), where the box-corner points it replaces overshoot a capsule by ~0.4 of its radius."""
    from graspbench.sim.kernel_pairs import _support, _support_exact

    rng = np.random.default_rng(8)
    xml = """<mujoco><worldbody>
      <geom type="sphere" size="0.011" pos="0.1 0 0" euler="10 20 30"/>
      <geom type="capsule" size="0.009 0.02" pos="0 0.1 0" euler="40 -15 5"/>
      <geom type="cylinder" size="0.012 0.015" pos="0 0 0.1" euler="-30 60 10"/>
      <geom type="ellipsoid" size="0.01 0.02 0.015" pos="0.05 0.05 0" euler="5 5 70"/>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
    kinds = np.asarray(m.geom_type, dtype=np.int64)
    size = np.array(m.geom_size)
    for g in range(m.ngeom):
        r, hl = size[g, 0], size[g, 1]
        if kinds[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            local = r * u
        elif kinds[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            local = np.concatenate([r * u + [0, 0, hl], r * u - [0, 0, hl]])
        elif kinds[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            rim = np.c_[r * u[:, :2] / np.linalg.norm(u[:, :2], axis=1, keepdims=True), np.zeros(len(u))]
            local = np.concatenate([rim + [0, 0, hl], rim - [0, 0, hl]])
        else:
            local = u * size[g]  # the ellipsoid's surface: a scaled sphere
        pts = d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T
        box = corners * np.abs(local).max(axis=0)  # the local bounding box's corners, as geom_vert
        ptr = np.array([0, 8], dtype=np.int64)
        scale = float(np.abs(local).max())
        for n in u[:50]:
            sep = np.array([[*n, 0.0]])
            gxpos, gxmat = d.geom_xpos[g:g + 1], d.geom_xmat[g:g + 1]
            exact = _support_exact(0, sep, 0, kinds[g:g + 1], size[g:g + 1], ptr, box, gxpos, gxmat)
            sampled = float((pts @ n).max())
            assert exact >= sampled, (g, n)
            assert exact - sampled <= 1e-3 * scale, (g, n, exact - sampled)  # the sampling: 20,000 directions
            assert _support(0, sep, 0, ptr, box, gxpos, gxmat) >= exact - 1e-12


@pytest.mark.parametrize("hand_name", HANDS)
def test_root_poses_equal_the_reference(hand_name):
    """The batch `root_poses` (one matmul over the stack, one `invert`) gives the very numbers of the
    per-pose `HandScene.root_qpos` (the reference's `set_gcp_pose`), bit for bit, on random poses,
    including rotations whose quaternion `mju_mat2Quat` returns with w < 0 (the sign rule)."""
    from scipy.spatial.transform import Rotation

    scene = HandScene(load_hand(hand_name), primitive_object("sphere", [0.035]))
    eng = ClosingEngine.of(scene)
    rng = np.random.default_rng(41)
    T = np.tile(np.eye(4), (500, 1, 1))
    T[:, :3, :3] = Rotation.random(500, random_state=42).as_matrix()
    T[:5, :3, :3] = np.diag([1.0, -1.0, -1.0])  # a half turn: w = 0, the sign rule's edge
    T[:, :3, 3] = rng.normal(0.0, 0.2, (500, 3))
    np.testing.assert_array_equal(eng.root_poses(T), eng.root_poses_reference(T))
    np.testing.assert_array_equal(eng.root_poses(T[0]), eng.root_poses_reference(T[0]))


def test_kernel_counters_are_consistent_and_deterministic():
    """`ClosingEngine.last_stats` (the benchmark's counters per closing): each subset count is within
    its set, and closing the same poses again gives the same counters and the same answers."""
    scene = HandScene(load_hand("armar3_right"), convex_parts_object("hammer", OBJECTS["hammer"]))
    poses = _approaches(scene, OBJECTS["hammer"], 6, seed=5)
    eng = ClosingEngine.of(scene)
    first = eng.close(poses)
    s = eng.last_stats.copy()
    assert s.shape == (len(poses), 16)
    assert (s[:, 3] + s[:, 4] <= s[:, 2]).all()  # distances and colliders in checks, of all queries
    assert (s[:, 7] <= s[:, 6]).all() and (s[:, 9] <= s[:, 8]).all() and (s[:, 11] <= s[:, 10]).all()
    assert (s[:, 12] + s[:, 13] <= s[:, 8] - s[:, 9]).all()  # answered without poses, of the visits
    again = eng.close(poses)
    np.testing.assert_array_equal(eng.last_stats, s)
    for field in ("q", "hit", "touching", "contact_point", "contact_distance"):
        np.testing.assert_array_equal(getattr(again, field), getattr(first, field))
