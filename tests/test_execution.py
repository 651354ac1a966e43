"""Grasp execution (paper §III-F): Z-compensation, AVPP against a rendered depth image, pose checks.

Real rendering and real MuJoCo collision checks, no mocks: a 60×80×100 mm box rendered at 0.42 m on
the optical axis, the ARMAR-III hand placed with its GCP inside it.
"""

import math

import numpy as np
import pytest
import trimesh

from graspbench.execution import (
    AvppResult,
    ExecutionError,
    HandPolytopes,
    avpp,
    check_depth,
    depth_points,
    restore_z,
    validate_pose,
    z_compensate,
)
from graspbench.hands import load_hand
from graspbench.render import DepthRenderer, PinholeCamera, select_backend
from graspbench.sim.scene import HandScene, primitive_object
from graspbench.transforms import invert, make_pose, rotation_about

HALF = np.array([0.03, 0.04, 0.05])  # box half-sizes, m
DIST = 0.42  # object centre on the optical axis, m
STEP = 0.005


# ---------------------------------------------------------------------- Z-compensation
def _synthetic_depth():
    """A 40×50 image: a 10×12 block of object pixels, half at 0.5 m and half at 0.75 m (mean 0.625
    exactly), the rest background."""
    d = np.zeros((40, 50), dtype=np.float32)
    d[10:20, 20:32] = 0.5
    d[10:15, 20:32] = 0.75
    return d


def test_z_compensation_shifts_the_object_mean_to_the_training_distance():
    d = _synthetic_depth()
    mask = d > 0
    assert mask.sum() == 120 and float(d[mask].astype(np.float64).mean()) == 0.625
    out, shift = z_compensate(d, 0.42)
    assert out.dtype == np.float32 and out.shape == d.shape
    assert shift == pytest.approx(0.625 - 0.42, abs=1e-12)
    assert abs(float(out[mask].astype(np.float64).mean()) - 0.42) < 1e-6
    assert (out[~mask] == 0).all()  # background stays background
    # one subtraction: every object pixel moved by the same shift (no re-projection, no rescaling)
    np.testing.assert_allclose(out[mask], d[mask] - shift, atol=1e-6)
    assert len(np.unique(out[mask])) == 2  # two depths in, two depths out
    np.testing.assert_allclose(np.unique(out[mask]), [0.5 - shift, 0.75 - shift], atol=1e-7)
    # the input is left untouched
    assert float(d[mask].astype(np.float64).mean()) == 0.625


def test_z_compensation_shifts_to_the_papers_42_cm_or_to_the_training_depth_when_asked():
    """run_method: by default ([execution] z_target = "paper") every method sees its image's object mean at
    [execution] distance (0.42 m, §III-F); with z_target = "training" a method with a training depth sees
    it there, one without at distance. The shift goes back onto the grasp."""
    from graspbench.benchmark import run_method, z_target
    from graspbench.execution import ExecutionConfig
    from graspbench.methods import GraspMethod

    seen = {}

    class Trained(GraspMethod):
        name = "trained"
        training_depth = 0.395

        def predict(self, depth, camera=None):
            seen["mean"] = float(depth[depth > 0].astype(np.float64).mean())
            return make_pose(np.eye(3), [0.0, 0.0, seen["mean"]])

    class Untrained(Trained):
        training_depth = None

    d = _synthetic_depth()
    paper = ExecutionConfig(avpp=False, distance=0.42)
    assert z_target(Trained(), paper) == 0.42 and z_target(Untrained(), paper) == 0.42
    ex = run_method(Trained(), d, None, paper, None)
    assert seen["mean"] == pytest.approx(0.42, abs=1e-6) and ex.z_shift == pytest.approx(0.625 - 0.42, abs=1e-9)
    assert ex.T_cam_pred[2, 3] == pytest.approx(0.625, abs=1e-6)  # shifted back onto the object
    cfg = ExecutionConfig(avpp=False, distance=0.42, z_target="training")
    assert z_target(Trained(), cfg) == 0.395 and z_target(Untrained(), cfg) == 0.42
    ex = run_method(Trained(), d, None, cfg, None)
    assert seen["mean"] == pytest.approx(0.395, abs=1e-6) and ex.z_shift == pytest.approx(0.625 - 0.395, abs=1e-9)
    assert ex.T_cam_pred[2, 3] == pytest.approx(0.625, abs=1e-6)
    ex = run_method(Untrained(), d, None, cfg, None)
    assert seen["mean"] == pytest.approx(0.42, abs=1e-6) and ex.z_shift == pytest.approx(0.625 - 0.42, abs=1e-9)


def test_z_compensation_of_a_closer_object_shifts_backwards():
    d = np.zeros((8, 8), dtype=np.float32)
    d[2:5, 2:5] = 0.30
    out, shift = z_compensate(d, 0.42)
    assert shift == pytest.approx(0.30 - 0.42, abs=1e-7)
    assert abs(float(out[d > 0].mean()) - 0.42) < 1e-6


def test_restore_z_adds_the_shift_to_z_only():
    T = make_pose(rotation_about([1, 2, 3], 0.7), [0.01, -0.02, 0.4])
    shift = 0.205
    out = restore_z(T, shift)
    assert out[2, 3] == T[2, 3] + shift
    rest = np.ones((4, 4), bool)
    rest[2, 3] = False
    assert (out[rest] == T[rest]).all()
    assert T[2, 3] == 0.4  # not modified in place


def test_z_compensation_round_trip_on_a_pose():
    """A grasp at the shifted object mean goes back to the original object mean."""
    d = _synthetic_depth()
    _, shift = z_compensate(d, 0.42)
    T = make_pose(np.eye(3), [0.0, 0.0, 0.42])
    assert restore_z(T, shift)[2, 3] == pytest.approx(0.625, abs=1e-12)


def test_empty_and_nan_images_are_errors_naming_the_problem():
    with pytest.raises(ExecutionError, match="no object pixels"):
        z_compensate(np.zeros((20, 20), np.float32))
    bad = _synthetic_depth()
    bad[12, 25] = np.nan
    with pytest.raises(ExecutionError, match="1 pixels are NaN"):
        z_compensate(bad)
    inf = _synthetic_depth()
    inf[0, 0] = np.inf
    with pytest.raises(ExecutionError, match="NaN or infinite"):
        check_depth(inf)
    neg = _synthetic_depth()
    neg[0, 0] = -0.1
    with pytest.raises(ExecutionError, match="negative depth"):
        check_depth(neg)
    with pytest.raises(ExecutionError, match="shape"):
        check_depth(np.ones((2, 3, 4), np.float32))


# ---------------------------------------------------------------------- AVPP
@pytest.fixture(scope="module")
def setup():
    select_backend()
    cam = PinholeCamera(200, 200, math.radians(55))
    box = trimesh.creation.box(extents=2 * HALF)
    renderer = DepthRenderer.for_mesh(box.vertices, box.faces, cam)
    T_cam_obj = make_pose(np.eye(3), [0.0, 0.0, DIST])
    depth = renderer.render(T_cam_obj)
    renderer.close()
    hand = load_hand("armar3_right")
    polytopes = HandPolytopes.from_hand(hand)
    scene = HandScene(hand, primitive_object("box", HALF))
    P, r = depth_points(depth, cam)
    return {"cam": cam, "depth": depth, "T_cam_obj": T_cam_obj, "hand": hand, "poly": polytopes, "scene": scene,
            "P": P, "r": r}


def _mujoco_collisions(s, T_cam_gcp):
    scene, hand = s["scene"], s["hand"]
    scene.set_joints(hand.preshape_vector(None))
    scene.set_gcp_pose(invert(s["T_cam_obj"]) @ T_cam_gcp)
    scene.forward()
    return scene.hand_object_collisions()


def test_the_rendered_box_is_its_front_face(setup):
    d = setup["depth"]
    mask = d > 0
    assert 500 < mask.sum() < 5000
    np.testing.assert_allclose(d[mask], DIST - HALF[2], atol=1e-4)  # the face at z = 0.37 m
    P, r = setup["P"], setup["r"]
    assert P.shape == (mask.sum(), 3) and r.shape == (mask.sum(),)
    np.testing.assert_allclose(r, 0.5 * P[:, 2] / setup["cam"].focal)  # half a pixel's footprint
    assert np.abs(P[:, 0]).max() == pytest.approx(HALF[0], abs=0.003)
    assert np.abs(P[:, 1]).max() == pytest.approx(HALF[1], abs=0.003)


def test_polytopes_approach_axis_is_the_gcp_z(setup):
    poly = setup["poly"]
    np.testing.assert_allclose(poly.approach, [0, 0, 1])
    assert len(poly.planes) == len(poly.links) == len(poly.radii) > 0
    assert all(E.shape[1] == 4 for E in poly.planes)
    np.testing.assert_allclose([np.linalg.norm(E[:, :3], axis=1) for E in poly.planes][0], 1.0, atol=1e-9)


@pytest.mark.parametrize("roll", [0.0, 0.7, 2.1])
def test_avpp_backs_the_hand_out_of_the_box_along_the_approach_axis(setup, roll):
    P, r, poly = setup["P"], setup["r"], setup["poly"]
    # GCP at the box centre, approach (GCP z) along camera +z, rolled about it
    T = make_pose(rotation_about([0, 0, 1], roll), [0.0, 0.0, DIST])
    assert _mujoco_collisions(setup, T), "the hand at the box centre must collide in MuJoCo"
    res = avpp(T, P, r, poly, step=STEP, max_distance=0.30)
    assert isinstance(res, AvppResult)
    assert res.needed and res.freed and res.steps >= 1
    assert res.links, "the links touching at the start are named"
    assert res.points == len(P)
    # a multiple of the step
    assert res.distance == pytest.approx(res.steps * STEP, abs=1e-12)
    # the motion: exactly along −approach, rotation unchanged
    a_cam = T[:3, :3] @ poly.approach
    move = res.T_cam_gcp[:3, 3] - T[:3, 3]
    np.testing.assert_allclose(move, -res.distance * a_cam, atol=1e-12)
    assert np.linalg.norm(np.cross(move, a_cam)) < 1e-12
    assert (res.T_cam_gcp[:3, :3] == T[:3, :3]).all()
    np.testing.assert_array_equal(res.T_cam_gcp[3], [0, 0, 0, 1])
    # the GCP ends in front of the box's visible face
    assert res.T_cam_gcp[2, 3] < DIST - HALF[2]
    # the result is free ...
    again = avpp(res.T_cam_gcp, P, r, poly, step=STEP)
    assert not again.needed and again.distance == 0.0 and again.freed
    assert not poly.colliding_links((P - res.T_cam_gcp[:3, 3]) @ res.T_cam_gcp[:3, :3], r)
    # ... and one step less is not: the first free step was taken
    less = res.T_cam_gcp.copy()
    less[:3, 3] += STEP * a_cam
    assert avpp(less, P, r, poly, step=STEP).needed
    # MuJoCo agrees against the real box: no hand link penetrates it
    assert _mujoco_collisions(setup, res.T_cam_gcp) == []


def test_a_tilted_approach_moves_along_its_own_axis(setup):
    P, r, poly = setup["P"], setup["r"], setup["poly"]
    R = rotation_about([0, 1, 0], math.radians(25)) @ rotation_about([0, 0, 1], 0.4)
    T = make_pose(R, [0.0, 0.0, DIST])
    res = avpp(T, P, r, poly, step=STEP)
    assert res.needed and res.freed
    a_cam = R @ poly.approach
    np.testing.assert_allclose(res.T_cam_gcp[:3, 3] - T[:3, 3], -res.steps * STEP * a_cam, atol=1e-12)
    assert not avpp(res.T_cam_gcp, P, r, poly, step=STEP).needed
    assert _mujoco_collisions(setup, res.T_cam_gcp) == []


def test_a_free_hand_is_returned_untouched(setup):
    P, r, poly = setup["P"], setup["r"], setup["poly"]
    T = make_pose(rotation_about([0, 0, 1], 0.3), [0.0, 0.0, DIST - 0.30])  # 25 cm in front of the face
    assert _mujoco_collisions(setup, T) == []
    res = avpp(T, P, r, poly, step=STEP)
    assert not res.needed and res.freed
    assert res.distance == 0.0 and res.steps == 0 and res.links == []
    assert (res.T_cam_gcp == T).all()
    assert res.T_cam_gcp is not T


def test_avpp_gives_up_beyond_max_distance(setup):
    P, r, poly = setup["P"], setup["r"], setup["poly"]
    T = make_pose(np.eye(3), [0.0, 0.0, DIST])
    full = avpp(T, P, r, poly, step=STEP, max_distance=0.30)
    assert full.freed and full.distance > 2 * STEP
    short = avpp(T, P, r, poly, step=STEP, max_distance=full.distance - 2 * STEP)
    assert short.needed and not short.freed
    # the last pose tried: the whole allowed distance, still colliding
    assert short.steps == full.steps - 2
    assert avpp(short.T_cam_gcp, P, r, poly, step=STEP).needed
    # exactly enough is enough
    exact = avpp(T, P, r, poly, step=STEP, max_distance=full.distance)
    assert exact.freed and exact.steps == full.steps


def test_avpp_agrees_with_stepping_and_testing(setup):
    """The closed form equals the paper's loop: step back, test every point, repeat."""
    P, r, poly = setup["P"], setup["r"], setup["poly"]
    T = make_pose(rotation_about([1, 0, 0], math.radians(15)), [0.005, -0.01, DIST + 0.01])
    res = avpp(T, P, r, poly, step=STEP)
    a_cam = T[:3, :3] @ poly.approach
    k = 0
    while True:
        t = T[:3, 3] - k * STEP * a_cam
        if not poly.colliding_links((P - t) @ T[:3, :3], r):
            break
        k += 1
    assert res.steps == k and k > 0


# ---------------------------------------------------------------------- validate_pose
def test_validate_pose_reasons():
    good = make_pose(rotation_about([0.2, 1, -0.3], 1.1), [0.01, 0.02, 0.4])
    assert validate_pose(good) == ""
    nan = good.copy()
    nan[0, 3] = np.nan
    assert "NaN" in validate_pose(nan)
    scaled = good.copy()
    scaled[:3, :3] *= 1.5
    why = validate_pose(scaled)
    assert "not a rotation matrix" in why and "det" in why
    mirror = good.copy()
    mirror[:3, 0] *= -1  # orthonormal, det −1
    assert "not a rotation matrix" in validate_pose(mirror)
    assert "shape" in validate_pose(np.eye(3))
    assert "shape" in validate_pose(None)
