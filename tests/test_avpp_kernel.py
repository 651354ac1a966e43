"""AVPP's compiled interval kernel against its numpy reference, for every shipped hand.

`HandPolytopes.collision_intervals` has a compiled fast path (`method="compiled"`, what the
evaluation uses) beside the plain whole-array reference (`method="numpy"`). Recorded cases: real
evaluation-object depth images (the renderer the evaluation uses, the object's visual mesh), and per
hand and object `CASES` GCP poses drawn around the object's points with random orientations, so that
some poses are free and some need AVPP. Per case: the same intervals (count, order, polytope) with
ends within `INTERVAL_TOL`; AVPP's result (steps, freed, links, final pose) identical.
"""

import numpy as np
import pytest

from graspbench import paths
from graspbench.dataset import ObjectGeometry
from graspbench.execution import INTERVAL_TOL, HandPolytopes, avpp, depth_points
from graspbench.hands import load_hand
from graspbench.render import DepthRenderer, PinholeCamera, select_backend
from graspbench.transforms import make_pose, rpy_to_matrix

HANDS = sorted(p.name for p in paths.hands_dir().iterdir() if (p / "hand.toml").is_file())
OBJECTS = ("apple", "bleach")  # a round YCB object and a tall one with a handle
CASES = 12
STEP, MAX_DISTANCE = 0.005, 0.30


@pytest.fixture(scope="module")
def clouds():
    """Camera-frame object points `(N, 3)` and radii `(N,)` (m) of each object at 0.42 m."""
    select_backend()
    cam = PinholeCamera(200, 200, np.radians(55.0))
    out = {}
    for name in OBJECTS:
        g = ObjectGeometry.load(name)
        r = DepthRenderer.for_mesh(g.vertices, g.faces, cam, name=name)
        depth = r.render(make_pose(rpy_to_matrix([0.3, -0.2, 0.5]), [0.01, -0.005, 0.42]))
        r.close()
        out[name] = depth_points(depth, cam)
    return out


def _cases(P, rng):
    """CASES GCP poses `(4, 4)` (camera frame): near a random object point, random orientation."""
    for _ in range(CASES):
        R = rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3))
        t = P[rng.integers(len(P))] + rng.normal(0.0, 0.03, 3)
        yield make_pose(R, t)


@pytest.mark.parametrize("hand_name", HANDS)
def test_compiled_intervals_and_avpp_equal_the_numpy_reference(hand_name, clouds):
    poly = HandPolytopes.from_hand(load_hand(hand_name))
    rng = np.random.default_rng(7)
    needed = intervals = 0
    for name, (P, r) in clouds.items():
        for T in _cases(P, rng):
            P_gcp = (P - T[:3, 3]) @ T[:3, :3]
            lo_c, hi_c, i_c = poly.collision_intervals(P_gcp, r)
            lo_n, hi_n, i_n = poly.collision_intervals(P_gcp, r, method="numpy")
            assert len(lo_c) == len(lo_n), f"{hand_name} on {name}: {len(lo_c)} intervals vs {len(lo_n)}"
            np.testing.assert_array_equal(i_c, i_n)
            np.testing.assert_allclose(lo_c, lo_n, rtol=0, atol=INTERVAL_TOL)
            np.testing.assert_allclose(hi_c, hi_n, rtol=0, atol=INTERVAL_TOL)
            a = avpp(T, P, r, poly, step=STEP, max_distance=MAX_DISTANCE)
            b = avpp(T, P, r, poly, step=STEP, max_distance=MAX_DISTANCE, method="numpy")
            assert (a.needed, a.steps, a.freed, a.links) == (b.needed, b.steps, b.freed, b.links), (hand_name, name)
            np.testing.assert_array_equal(a.T_cam_gcp, b.T_cam_gcp)
            needed += a.needed
            intervals += len(lo_c)
    # the cases exercise both branches: some poses collide with the points and some do not
    assert 0 < needed < CASES * len(OBJECTS), f"{hand_name}: {needed} of {CASES * len(OBJECTS)} poses need AVPP"
    assert intervals > 0


def test_the_kernel_handles_planes_parallel_to_the_approach_and_empty_input():
    """A unit cube, four of whose faces are parallel to the approach (z): a point
    beside the cube's path never collides, one on it collides for the cube's depth; no points, no
    intervals."""
    E = np.array([[1, 0, 0, -0.5], [-1, 0, 0, -0.5], [0, 1, 0, -0.5], [0, -1, 0, -0.5],
                  [0, 0, 1, -0.5], [0, 0, -1, -0.5]], dtype=np.float64)
    poly = HandPolytopes([E], np.zeros((1, 3)), np.array([np.sqrt(0.75)]), ["cube"], np.array([0.0, 0.0, 1.0]))
    P = np.array([[0.0, 0.0, -2.0], [0.7, 0.0, -2.0], [0.0, 0.0, 2.0]])
    for method in ("compiled", "numpy"):
        lo, hi, idx = poly.collision_intervals(P, np.zeros(3), method)
        np.testing.assert_allclose(lo, [1.5])  # the first point enters at δ = 1.5 and leaves at 2.5
        np.testing.assert_allclose(hi, [2.5])
        np.testing.assert_array_equal(idx, [0])
        assert [len(x) for x in poly.collision_intervals(np.zeros((0, 3)), np.zeros(0), method)] == [0, 0, 0]
    with pytest.raises(ValueError, match="method"):
        poly.collision_intervals(P, np.zeros(3), "fast")
