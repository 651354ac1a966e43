"""A hand's own approach axis (`hand.toml` `approach_axis`, GCP frame: +z for ARMAR-III and the
grippers, −z for LEAP, −y for the Shadow Hand) wherever a rule was written for ARMAR-III's +z: the
centroid baseline's approach along the viewing ray, and Φ (the comfortable pose) by which the dataset
labels a view and the oracle selects a grasp."""

import numpy as np
import pytest

from graspbench import paths
from graspbench.execution import avpp, depth_points
from graspbench.hands import load_hand
from graspbench.render import DepthRenderer, PinholeCamera, select_backend
from graspbench.transforms import make_pose

HANDS = sorted(p.name for p in paths.hands_dir().iterdir() if (p / "hand.toml").is_file())
STEP, MAX_DISTANCE = 0.005, 0.30


@pytest.mark.parametrize("approach", [(0, 0, 1), (0, 0, -1), (0, -1, 0), (1, 0, 0), (0.3, -0.5, 0.8)])
def test_approach_alignment_maps_the_axis_onto_z(approach):
    from graspbench.transforms import approach_alignment

    Q = approach_alignment(approach)
    a = np.asarray(approach, float) / np.linalg.norm(approach)
    np.testing.assert_allclose(Q @ a, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    assert np.linalg.det(Q) == pytest.approx(1.0)


@pytest.mark.parametrize("hand_name", HANDS)
def test_the_centroid_baseline_approaches_along_the_hands_own_axis_and_avpp_frees_it(hand_name):
    """Every shipped hand, a 60×80×100 mm box face-on at 0.42 m: the centroid grasp puts the hand's
    approach axis (LEAP −z, Shadow −y, the others +z) on the viewing ray, and after AVPP the open hand
    is clear of the box in MuJoCo (its hull is the box itself, and nothing of it hides behind the
    visible face's silhouette). Before the fix the LEAP and Shadow hands were turned so that AVPP pushed
    them into the object (LEAP centroid: 1.2% valid)."""
    import trimesh

    from graspbench.execution import HandPolytopes
    from graspbench.methods.baselines import CentroidMethod
    from graspbench.sim.scene import HandScene, primitive_object
    from graspbench.transforms import invert

    select_backend()
    half = np.array([0.03, 0.04, 0.05])
    cam = PinholeCamera(200, 200, np.radians(55.0))
    box = trimesh.creation.box(extents=2 * half)
    r = DepthRenderer.for_mesh(box.vertices, box.faces, cam)
    T_cam_obj = make_pose(np.eye(3), [0.0, 0.0, 0.42])
    depth = r.render(T_cam_obj)
    r.close()
    hand = load_hand(hand_name)
    T = CentroidMethod(hand.approach_axis).predict(depth, cam)
    a_cam = T[:3, :3] @ (np.asarray(hand.approach_axis, float) / np.linalg.norm(hand.approach_axis))
    ray = T[:3, 3] / np.linalg.norm(T[:3, 3])
    np.testing.assert_allclose(a_cam, ray, atol=1e-9)
    poly = HandPolytopes.from_hand(hand)
    P, rad = depth_points(depth, cam)
    res = avpp(T, P, rad, poly, step=STEP, max_distance=MAX_DISTANCE)
    assert res.freed
    scene = HandScene(hand, primitive_object("box", half))
    scene.set_joints(hand.preshape_vector(None))
    scene.set_gcp_pose(invert(T_cam_obj) @ res.T_cam_gcp)
    scene.forward()
    assert scene.hand_object_collisions() == [], f"{hand_name}: the AVPP'd centroid grasp collides"



@pytest.mark.parametrize("hand_name", HANDS)
def test_phi_is_turned_to_the_hands_approach_and_the_oracle_picks_the_grasp_approaching_along_it(hand_name):
    """Φ's z is ARMAR-III's approach (into the scene); for any hand, SampleConfig's Φ puts the hand's
    approach axis there, so of two grasps at the same point — one approaching along Φ's z, one from
    the opposite side — the label and the oracle take the first. Before, LEAP's oracle approached every
    object from behind (towards the camera) and Shadow's from the side."""
    from graspbench.dataset import SampleConfig, select_grasp
    from graspbench.tasks import load_task
    from graspbench.transforms import approach_alignment, rotation_about

    task = load_task("table1-quick")
    hand = load_hand(hand_name)
    plain = SampleConfig.from_section(task.config["dataset"])
    cfg = SampleConfig.from_section(task.config["dataset"], hand.approach_axis)
    a = np.asarray(hand.approach_axis, float) / np.linalg.norm(hand.approach_axis)
    np.testing.assert_allclose(cfg.phi[:3, :3] @ a, plain.phi[:3, 2], atol=1e-12)
    np.testing.assert_array_equal(cfg.phi[:3, 3], plain.phi[:3, 3])
    if np.allclose(a, [0, 0, 1]):
        np.testing.assert_array_equal(cfg.phi, plain.phi)  # ARMAR-III and the grippers: Φ as written
    good = cfg.phi.copy()
    bad = cfg.phi.copy()
    bad[:3, :3] = rotation_about(plain.phi[:3, 1], np.pi) @ cfg.phi[:3, :3]  # approach from the other side
    i, _ = select_grasp(np.stack([bad, good]), cfg.phi, cfg.theta, cfg.omega)
    assert i == 1
    assert approach_alignment(a) @ a == pytest.approx([0, 0, 1])
