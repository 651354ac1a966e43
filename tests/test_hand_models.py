"""Any real hand: placement with a posed root body, ids from built elements, couplings (reference loop
and engine alike), load-time validation with named errors, and the shipped Menagerie hands."""

import shutil
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspbench import paths
from graspbench.errors import SpecError
from graspbench.hands import load_hand
from graspbench.hands.show import ball_scene, check_power_grasp_center
from graspbench.sim import HandScene, close_hand, primitive_object
from graspbench.sim.engine import ClosingEngine
from graspbench.transforms import make_pose, rpy_to_matrix

HANDS = sorted(p.name for p in paths.hands_dir().iterdir() if (p / "hand.toml").is_file())

# A small two-finger hand whose root body is offset and rotated (like Menagerie's 2F-85 base_mount
# and Shadow forearm), with a joint equality (the right finger mirrors the left) and an actuated fixed
# tendon (the left tip shares the left middle joint's tendon): every coupling kind the MJCF states.
TOY_XML = """<mujoco model="toy">
  <compiler angle="radian"/>
  <default><geom type="box" group="3" rgba="0.6 0.6 0.65 1"/></default>
  <worldbody>
    <body name="mount" pos="0.01 -0.02 0.007" quat="0.5 0.5 -0.5 0.5">
      <geom name="mount_visual" size="0.035 0.02 0.01" contype="0" conaffinity="0" group="2"/>
      <geom name="mount" size="0.035 0.02 0.01"/>
      <body name="palm" pos="0 0 0.02" euler="0.3 0 0">
        <geom name="palm" size="0.035 0.02 0.01"/>
        <site name="gcp" pos="0 0 0.07" euler="0 0 0.4"/>
        <body name="left" pos="-0.03 0 0.01">
          <joint name="left_j" axis="0 1 0" range="0 1.4"/>
          <geom name="left" pos="0 0 0.025" size="0.006 0.012 0.025"/>
          <body name="left_mid" pos="0 0 0.05">
            <joint name="left_mid_j" axis="0 1 0" range="0 1.4"/>
            <geom name="left_mid" pos="0 0 0.015" size="0.006 0.012 0.015"/>
            <body name="left_tip" pos="0 0 0.03">
              <joint name="left_tip_j" axis="0 1 0" range="0 1.0"/>
              <geom name="left_tip" pos="0 0 0.012" size="0.006 0.012 0.012"/>
            </body>
          </body>
        </body>
        <body name="right" pos="0.03 0 0.01">
          <joint name="right_j" axis="0 1 0" range="-1.4 0"/>
          <geom name="right" pos="0 0 0.03" size="0.006 0.012 0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="left_flex"><joint joint="left_mid_j" coef="1"/><joint joint="left_tip_j" coef="2"/></fixed></tendon>
  <equality><joint joint1="right_j" joint2="left_j" polycoef="0 -1 0 0 0"/></equality>
  <actuator><position name="left_flex" tendon="left_flex" kp="1"/><position name="left" joint="left_j" kp="1"/></actuator>
</mujoco>
"""

TOY_TOML = """name = "toy"
mjcf = "toy.xml"
base_body = "palm"
gcp_site = "gcp"
tcp_site = "gcp"
approach_axis = [0.0, 0.0, 1.0]
static_links = ["mount", "palm"]
closing_step = 0.02
power_grasp_center = [0.0, 0.0, 0.07]

[[actors]]
name = "fingers"
joints = ["left_j", "left_mid_j"]
"""


def toy_hand(tmp_path: Path, xml: str = TOY_XML, toml: str = TOY_TOML) -> Path:
    folder = tmp_path / "toy"
    folder.mkdir(exist_ok=True)
    (folder / "toy.xml").write_text(xml)
    (folder / "hand.toml").write_text(toml)
    return folder


def _site_world(scene, site):
    mujoco.mj_kinematics(scene.model, scene.data)
    return scene.site_pose(site)


# ---------------------------------------------------------------- placement and ids (bugs 1, 9)
def test_posed_root_places_the_gcp_exactly(tmp_path):
    hand = load_hand(toy_hand(tmp_path))
    scene = HandScene(hand, primitive_object("sphere", [0.02]))
    T = make_pose(rpy_to_matrix((0.4, -1.1, 2.5)), [0.1, 0.2, 0.3])
    scene.set_gcp_pose(T)
    np.testing.assert_allclose(_site_world(scene, "gcp"), T, atol=1e-9)
    scene.set_base_pose(T)
    mujoco.mj_kinematics(scene.model, scene.data)
    b = scene.base_body
    np.testing.assert_allclose(scene.data.xpos[b], T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(scene.data.xmat[b].reshape(3, 3), T[:3, :3], atol=1e-9)
    np.testing.assert_allclose(scene.base_pose(), T, atol=1e-9)


@pytest.mark.parametrize("hand_name", HANDS)
def test_every_shipped_hand_places_its_gcp_exactly(hand_name):
    hand = load_hand(hand_name)
    scene = HandScene(hand, None)
    T = make_pose(rpy_to_matrix((0.2, 0.5, -0.7)), [0.1, 0.2, 0.3])
    scene.set_gcp_pose(T)
    np.testing.assert_allclose(_site_world(scene, hand.gcp_site), T, atol=1e-9)


def test_object_with_a_free_joint_is_not_moved_by_the_hand(tmp_path):
    """The object is attached first and hangs from its own free joint: placing the hand must move the
    hand's free joint (found from the element the scene built), not the first free joint in the model."""
    hand = load_hand(toy_hand(tmp_path))
    scene = HandScene(hand, primitive_object("box", [0.02, 0.02, 0.02]), free_object=True)
    obj_q = scene.data.qpos[scene.object_qadr:scene.object_qadr + 7].copy()
    assert scene.object_qadr != scene.root_qadr
    T = make_pose(rpy_to_matrix((0.1, 0.2, 0.3)), [0.05, -0.04, 0.2])
    scene.set_gcp_pose(T)
    np.testing.assert_array_equal(scene.data.qpos[scene.object_qadr:scene.object_qadr + 7], obj_q)
    np.testing.assert_allclose(_site_world(scene, "gcp"), T, atol=1e-9)
    assert set(scene.link_of_geom.values()) == {"mount", "palm", "left", "left_mid", "left_tip", "right"}
    assert (scene.owner[scene.object_geoms] == -2).all() and len(scene.object_geoms) == 1


# ---------------------------------------------------------------- couplings (bug 2)
def test_couplings_read_from_the_mjcf(tmp_path):
    hand = load_hand(toy_hand(tmp_path))
    got = {c.joint: (c.driver, c.polycoef[:2], c.root) for c in hand.couplings}
    assert got == {"right_j": ("left_j", (0.0, -1.0), "left_j"), "left_tip_j": ("left_mid_j", (0.0, 0.5), "left_mid_j")}
    assert hand.actors[0].links == ("left", "left_mid", "left_tip", "right")


def test_coupled_joints_follow_and_a_coupled_collision_reverts_the_step(tmp_path):
    """The right finger only moves through the equality: it must stop on the object like the left
    one, and both take the same number of steps (joint values mirrored, clamped to their ranges)."""
    hand = load_hand(toy_hand(tmp_path))
    scene = HandScene(hand, primitive_object("box", [0.012, 0.02, 0.02]))
    scene.set_gcp_pose(make_pose(t=[0.0, 0.0, 0.0]) @ np.linalg.inv(make_pose(t=[0, 0, -0.02])))
    r = close_hand(scene, method="naive")
    m, d = scene.model, scene.data
    qr = d.qpos[m.jnt_qposadr[scene._hand_id("joint", "right_j")]]
    qt = d.qpos[m.jnt_qposadr[scene._hand_id("joint", "left_tip_j")]]
    assert qr == -r.q[0] and qt == min(0.5 * r.q[1], 1.0)
    assert {"left", "right"} <= r.touching_links or {"left_mid", "right"} <= r.touching_links, r.touching_links
    assert not scene.hand_object_collisions()


@pytest.mark.parametrize("obj", ["box", "sphere"])
def test_engine_equals_reference_on_a_coupled_box_hand(tmp_path, obj):
    """Couplings and box-box pairs (MuJoCo's post-filtered collider) through both closings."""
    hand = load_hand(toy_hand(tmp_path))
    shape = primitive_object("box", [0.012, 0.015, 0.015]) if obj == "box" else primitive_object("sphere", [0.017])
    scene = HandScene(hand, shape)
    rng = np.random.default_rng(5)
    poses = [make_pose(rpy_to_matrix(rng.uniform(-0.15, 0.15, 3)), rng.uniform(-0.004, 0.004, 3))
             for _ in range(8)]
    poses.append(hand.site_pose_in_base("gcp"))  # the palm at the object's centre: an initial collision
    eng = ClosingEngine.of(scene)
    batch = eng.close(np.array(poses))
    for i, T in enumerate(poses):
        scene.set_gcp_pose(T)
        ref = close_hand(scene, method="naive")
        got = eng.result(batch, i)
        assert got.initial_collision == ref.initial_collision and got.colliding_links == ref.colliding_links
        np.testing.assert_array_equal(got.q, ref.q)
        assert got.touching_links == ref.touching_links
        for a, b in zip(got.contacts, ref.contacts):
            np.testing.assert_array_equal(a.point, b.point)
    assert batch.initial_collision[-1]
    assert batch.touching[:-1].any(axis=1).sum() >= 4  # most closings end on the object


@pytest.mark.parametrize("hand_name", HANDS)
def test_every_shipped_hand_runs_on_the_engine(hand_name):
    scene = HandScene(load_hand(hand_name), primitive_object("sphere", [0.035]))
    ClosingEngine.of(scene)  # raises EngineUnsupported otherwise
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scene.set_base_pose(make_pose(t=-np.array(scene.hand.power_grasp_center)))
        close_hand(scene)


def test_2f85_pads_stay_parallel_and_both_touch_the_ball():
    hand = load_hand("robotiq_2f85")
    scene = ball_scene(hand)
    m, d = scene.model, scene.data
    pads = [scene._hand_id("body", b) for b in ("left_pad", "right_pad")]
    mujoco.mj_kinematics(m, d)
    R0 = [d.xmat[p].reshape(3, 3).copy() for p in pads]
    r = close_hand(scene)
    assert {"left_pad", "right_pad"} <= r.touching_links
    assert r.q[0] > 0.1
    mujoco.mj_kinematics(m, d)
    for p, R in zip(pads, R0):  # the pads translate, they do not turn (the four-bar keeps them parallel)
        np.testing.assert_allclose(d.xmat[p].reshape(3, 3), R, atol=1e-4)


def test_2f85_fingers_close_independently_on_an_off_centre_box():
    """`uncouple` releases the MJCF's left/right driver equality: each finger is an actor and closes
    until its own pad touches, so a box 12 mm off the centre line is touched by both pads (with the
    equality, closing stopped at the first pad). An `uncouple` entry that names no equality is an error."""
    import trimesh

    from graspbench.sim.scene import convex_parts_object

    hand = load_hand("robotiq_2f85")
    assert [a.name for a in hand.actors] == ["left", "right"]
    box = trimesh.creation.box(extents=[0.03, 0.03, 0.03])
    scene = HandScene(hand, convex_parts_object("box", [box]))
    T = np.eye(4)
    # move the box off the pads' centre line: the GCP pose shifted along each of its axes in turn
    for axis in range(3):
        T2 = T.copy()
        T2[:3, 3] = 0.012 * np.eye(3)[axis]
        scene.set_gcp_pose(T2)
        r = close_hand(scene)
        if r.initial_collision:
            continue
        if {"left_pad", "right_pad"} & r.touching_links:
            assert {"left_pad", "right_pad"} <= r.touching_links, (axis, r.touching_links)
            assert abs(r.q[0] - r.q[1]) > 1e-3  # the fingers stopped at different angles
            break
    else:
        raise AssertionError("no offset along a GCP axis brought a pad onto the box")


def test_uncouple_must_name_an_equality(tmp_path):
    src = load_hand("robotiq_2f85").folder
    dst = tmp_path / "robotiq_2f85"
    shutil.copytree(src, dst)
    toml = dst / "hand.toml"
    toml.write_text(toml.read_text().replace('uncouple = ["right_driver_joint"]', 'uncouple = ["left_follower"]'))
    _err(dst, "uncouple", "left_follower", "no active <equality joint>")


def test_2f85_couplings_satisfy_the_four_bar_constraints():
    """The fitted couplings keep each finger's <connect> equality satisfied over the driver's range."""
    hand = load_hand("robotiq_2f85")
    m = hand.compile()
    d = mujoco.MjData(m)
    scene = HandScene(hand, None)
    for th in np.linspace(0, 0.9, 10):
        scene.set_joints([th, th])
        hand_q = {j: scene.data.qpos[scene.model.jnt_qposadr[scene._hand_id("joint", j)]]
                  for j in [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(m.njnt)]}
        for k in range(m.njnt):
            d.qpos[m.jnt_qposadr[k]] = hand_q[mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, k)]
        mujoco.mj_kinematics(m, d)
        for e in range(m.neq):
            if m.eq_type[e] != mujoco.mjtEq.mjEQ_CONNECT:
                continue
            b1, b2 = m.eq_obj1id[e], m.eq_obj2id[e]
            p1 = d.xpos[b1] + d.xmat[b1].reshape(3, 3) @ m.eq_data[e, :3]
            p2 = d.xpos[b2] + d.xmat[b2].reshape(3, 3) @ m.eq_data[e, 3:6]
            assert np.linalg.norm(p1 - p2) < 1e-5, (th, e)  # m; the follower clamps at 0.9 rad (fit: 0.90002)


def test_shadow_distal_joints_follow_their_middle_joints():
    hand = load_hand("shadow_hand_right")
    assert {c.joint: c.driver for c in hand.couplings} == {f"rh_{f}J1": f"rh_{f}J2" for f in ("FF", "MF", "RF", "LF")}
    scene = ball_scene(hand)
    r = close_hand(scene)
    m, d = scene.model, scene.data
    for f in ("FF", "MF", "RF", "LF"):
        j1 = d.qpos[m.jnt_qposadr[scene._hand_id("joint", f"rh_{f}J1")]]
        j2 = r.q[hand.joint_names.index(f"rh_{f}J2")]
        assert j1 == min(j2, 1.5708) and j2 > 0.2, f  # they curled, J1 = J2
    assert len(r.touching_actors) >= 3


# ---------------------------------------------------------------- validation at load (bug 3)
def _err(folder, *fragments):
    with pytest.raises(SpecError) as exc:
        load_hand(folder)
    for f in fragments:
        assert f in str(exc.value), str(exc.value)
    return str(exc.value)


def test_collision_body_neither_static_nor_moved_is_named(tmp_path):
    folder = toy_hand(tmp_path, toml=TOY_TOML.replace('static_links = ["mount", "palm"]', 'static_links = ["palm"]'))
    _err(folder, "hand.toml", "static_links", "'mount'", "'mount'", "collision geometry")


def test_collision_geoms_in_the_worldbody_are_named(tmp_path):
    folder = toy_hand(tmp_path, xml=TOY_XML.replace('<worldbody>', '<worldbody><geom name="loose" size="0.01 0.01 0.01"/>'))
    _err(folder, "toy.xml", "'loose'", "<worldbody>")


def test_unsupported_joint_types_are_named(tmp_path):
    folder = toy_hand(tmp_path, xml=TOY_XML.replace('<body name="mount" pos="0.01 -0.02 0.007" quat="0.5 0.5 -0.5 0.5">',
                                                    '<body name="mount" pos="0.01 -0.02 0.007" quat="0.5 0.5 -0.5 0.5"><freejoint name="float"/>'))
    _err(folder, "toy.xml", "float", "'mount'", "free joint", "remove it")
    folder = toy_hand(tmp_path, xml=TOY_XML.replace('<site name="gcp"', '<body name="wobbly"><joint name="wobble" '
                                                    'type="ball"/><geom name="wobbly" size="0.003 0.003 0.003"/></body><site name="gcp"'))
    _err(folder, "toy.xml", "wobble", "'wobbly'", "ball joint")


def test_a_coupled_joint_listed_as_an_actor_joint_is_named(tmp_path):
    folder = toy_hand(tmp_path, toml=TOY_TOML.replace('joints = ["left_j", "left_mid_j"]', 'joints = ["left_j", "left_mid_j", "right_j"]'))
    _err(folder, "right_j", "driven by an actor", "left_j")


def test_a_closed_chain_without_couplings_is_named(tmp_path):
    src = load_hand("robotiq_2f85").folder
    dst = tmp_path / "robotiq_2f85"
    shutil.copytree(src, dst)
    toml = dst / "hand.toml"
    text = toml.read_text()
    toml.write_text(text[:text.index("[[couplings]]")] + text[text.index("# The model has no sites"):])
    _err(dst, "couplings", "<connect", "_follower_joint", "_spring_link_joint", "[[couplings]]")


def test_a_power_grasp_centre_inside_the_hand_is_named(tmp_path):
    folder = toy_hand(tmp_path, toml=TOY_TOML.replace("power_grasp_center = [0.0, 0.0, 0.07]",
                                                      "power_grasp_center = [0.0, 0.0, 0.01]"))
    hand = load_hand(folder)
    with pytest.raises(SpecError, match=r"hand.toml: power_grasp_center: the open hand already penetrates .*palm"):
        check_power_grasp_center(hand)


@pytest.mark.parametrize("hand_name", HANDS)
def test_shipped_power_grasp_centres_are_free(hand_name):
    check_power_grasp_center(load_hand(hand_name))


def test_box_box_penetration_matches_mj_collision_with_its_post_filter():
    """The kernel's box-box answer (collider + MuJoCo's post-filter) against mj_collision itself, on
    random poses and on deep overlaps of aligned boxes. (With mujoco 4.0.1 the filter removed no
    contact in these cases; the kernel applies it so that it agrees wherever it does.)"""
    from graspbench.sim import mjffi
    from graspbench.sim.engine import collider_order
    from graspbench.sim.kernel_pairs import _collider_penetrates

    xml = """<mujoco><option><flag gravity="disable"/></option><worldbody>
      <body name="a"><freejoint/><geom name="a" type="box" size="0.03 0.02 0.01"/></body>
      <body name="b"><freejoint/><geom name="b" type="box" size="0.02 0.025 0.015"/></body>
    </worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    f1, f2 = collider_order(m, 0, 1)
    fn = mjffi.collision_function(int(m.geom_type[f1]), int(m.geom_type[f2]))
    outside = mjffi.address("mju_outsideBox")
    con = np.zeros((mjffi.MAXCONPAIR, mjffi.PRECONTACT_DOUBLES))
    scratch, good = np.zeros(3), np.zeros(mjffi.MAXCONPAIR, dtype=np.bool_)
    rng = np.random.default_rng(0)
    cases = []
    for _ in range(300):
        q = rng.normal(size=4)
        cases.append((rng.uniform(-0.04, 0.04, 3), q / np.linalg.norm(q)))
    for k in range(20):  # aligned, one deep inside the other
        cases.append((rng.uniform(-0.004, 0.004, 3), np.array([1.0, 0, 0, 0])))
    for t, quat in cases:
        d.qpos[:] = [0, 0, 0, 1, 0, 0, 0, *t, *quat]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        ref = bool((d.contact.dist[:d.ncon] < 0).any())
        got = _collider_penetrates(fn, m._address, d._address, con, con.ctypes.data, f1, f2, 0.0, 1, outside,
                                   np.array(m.geom_size), scratch, scratch.ctypes.data, d.geom_xpos.ctypes.data,
                                   d.geom_xmat.ctypes.data, good)
        assert got == ref, (t, quat)
    assert sum(1 for t, q in cases if np.abs(t).max() < 0.005) >= 20  # deep overlaps were among them
