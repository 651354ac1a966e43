"""The dynamic hold test (graspbench.physics.hold): physics cases that must hold or must not, the
bounds of energy and penetration, divergence as a recorded failure, and the configuration's errors.

Scenes are small (one primitive object) and the step counts are the defaults' (the real code path);
each test runs in well under a second."""

import shutil
import warnings
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from graspbench.hands import load_hand
from graspbench.physics.hold import (DIRECTIONS, HandHoldGains, HoldConfig, HoldError, HoldTester,
                                     hand_hold_gains)
from graspbench.sim.closing import close_hand
from graspbench.sim.scene import HandScene, primitive_object

GAINS = HandHoldGains()  # the documented defaults, explicitly (no warning in these tests)


def power_grasp(hand_name: str, kind: str, size):
    """(hand, object model, kinematic scene, T_obj_gcp (4, 4), closing) of the hand placed so that its
    `power_grasp_center` sits at the object's origin, closed from the open hand."""
    hand = load_hand(hand_name)
    obj = primitive_object(kind, size)
    scene = HandScene(hand, obj)
    T_base = np.eye(4)
    T_base[:3, 3] = -np.asarray(hand.power_grasp_center)
    scene.set_base_pose(T_base)
    scene.forward()
    T = scene.site_pose()
    scene.set_gcp_pose(T)
    closing = close_hand(scene)
    assert not closing.initial_collision
    return hand, obj, scene, T, closing


@pytest.mark.parametrize("kind,size", [("sphere", [0.03]), ("box", [0.02, 0.02, 0.02])])
def test_two_opposite_soft_pads_hold(kind, size):
    hand, obj, scene, T, closing = power_grasp("parallel_gripper", kind, size)
    assert closing.touching_links == {"left_finger", "right_finger"}
    tester = HoldTester(hand, obj, HoldConfig(), GAINS, kinematic=scene)
    assert tester.condim == 4  # the gripper's protocol is soft: torsional friction on
    r = tester.test(T, closing.q)
    assert r.held and r.direction is None and r.failure == ""
    assert set(r.per_direction) == {n for n, _ in DIRECTIONS}
    assert r.position < 0.005 and r.angle < np.radians(5)
    assert r.settle_position < 0.005 and r.to_dict()["settle_position"] == r.settle_position
    # the same grasp again on the reset MjData: the same numbers (the scene is reused per grasp)
    again = tester.test(T, closing.q)
    assert again.to_dict() == r.to_dict()


def test_one_touching_finger_does_not_hold():
    hand, obj, scene, T, closing = power_grasp("parallel_gripper", "sphere", [0.03])
    q = closing.q.copy()
    q[hand.joint_names.index("right_jaw")] = 0.0  # the right jaw back open: only the left one touches
    r = HoldTester(hand, obj, HoldConfig(), GAINS, kinematic=scene).test(T, q)
    assert not r.held and r.failure == ""
    assert r.direction is not None
    assert r.position > HoldConfig().position_threshold or r.angle > HoldConfig().angle_threshold


def test_no_grip_no_torsion_a_pinch_slips_under_load():
    """Without the squeeze (grip 0) the pads only touch: any load moves the sphere away."""
    hand, obj, scene, T, closing = power_grasp("parallel_gripper", "sphere", [0.03])
    cfg = replace(HoldConfig(), grip_slide=0.0, grip_hinge=0.0)
    r = HoldTester(hand, obj, cfg, GAINS, kinematic=scene).test(T, closing.q)
    assert not r.held


def test_armar3_power_grasp_of_a_box_holds():
    hand, obj, scene, T, closing = power_grasp("armar3_right", "box", [0.025, 0.025, 0.04])
    assert len(closing.contacts) >= 3
    tester = HoldTester(hand, obj, HoldConfig(), GAINS, kinematic=scene)
    assert tester.condim == 3  # ARMAR-III's protocol is Simox's: hard point contacts
    r = tester.test(T, closing.q)
    assert r.held, r
    # the object weighs what its own model says (the free joint sits on a massless attachment frame)
    alone = mujoco.MjModel.from_xml_string(obj.to_xml_string())
    assert tester.mass == pytest.approx(float(alone.body_subtreemass[0])) and tester.mass > 0.2
    assert r.steps == HoldConfig().settle_steps + 6 * HoldConfig().steps


def test_energy_stays_bounded():
    """A held grasp: the object's kinetic energy stays that of mm/s creep, far below the divergence
    bound, over every direction's load."""
    hand, obj, scene, T, closing = power_grasp("armar3_right", "box", [0.025, 0.025, 0.04])
    tester = HoldTester(hand, obj, HoldConfig(), GAINS, kinematic=scene)
    r = tester.test(T, closing.q)
    assert r.held
    bound = 0.5 * tester.mass * 0.2 ** 2  # 0.2 m/s
    assert 0.0 < r.max_kinetic_energy < bound
    assert bound < 0.5 * tester.mass * HoldConfig().max_speed ** 2


def test_initial_penetration_is_reported_and_bounded():
    hand, obj, scene, T, closing = power_grasp("parallel_gripper", "box", [0.02, 0.02, 0.02])
    tester = HoldTester(hand, obj, HoldConfig(), GAINS, kinematic=scene)
    # the kinematic closing stops before penetrating: at most nothing at its final joints
    assert tester.reset(T, closing.q) <= 1e-6
    assert tester.test(T, closing.q).penetration <= 1e-6
    # each jaw 3 mm further in (slide joints, m): the box is penetrated by 3 mm minus the closing's gap
    deeper = closing.q + 0.003
    pen = tester.reset(T, deeper)
    assert 0.003 - hand.joints[0].step - 1e-6 <= pen <= 0.003 + 1e-6
    assert tester.test(T, deeper).penetration == pytest.approx(pen)


def test_diverging_simulation_is_a_recorded_failure():
    """Servos far too stiff for the timestep (no damping, a tiny rotor): the state blows up. The test
    returns a failure with its reason, held False, and raises nothing."""
    hand, obj, scene, T, closing = power_grasp("parallel_gripper", "sphere", [0.03])
    wild = HandHoldGains(kp_slide=1e9, force_slide=1e9, damping_slide=0.0, armature_slide=1e-6)
    cfg = replace(HoldConfig(), timestep=0.01, solref=(0.02, 1.0))
    r = HoldTester(hand, obj, cfg, wild, kinematic=scene).test(T, closing.q + 0.01)
    assert not r.held
    assert r.failure.startswith(("diverged", "MuJoCo raised")), r
    assert r.direction is None


def test_config_section_unknown_and_bad_keys_are_named():
    with pytest.raises(HoldError, match=r"\[evaluation.hold\].*unknown key\(s\) 'stepz'.*known: .*steps"):
        HoldConfig.from_section({"stepz": 100})
    with pytest.raises(HoldError, match="condim = 5"):
        HoldConfig.from_section({"condim": 5})
    with pytest.raises(HoldError, match="steps: expected an integer"):
        HoldConfig.from_section({"steps": 1.5})
    with pytest.raises(HoldError, match="below 2 × timestep"):
        HoldConfig.from_section({"timestep": 0.02})
    cfg = HoldConfig.from_section({"steps": 50, "solref": [0.01, 1], "integrator": "implicit"})
    assert cfg.steps == 50 and cfg.solref == (0.01, 1.0) and cfg.integrator == "implicit"
    assert HoldConfig.from_section(None) == HoldConfig()


def test_task_schema_checks_evaluation_hold():
    from graspbench.tasks import TaskError, load_task

    task = load_task("smoke")
    with pytest.raises(TaskError, match=r"smoke.toml \[evaluation.hold\].*unknown key\(s\) 'force'"):
        task.with_overrides(evaluation={"hold": {"force": 2.0}})
    ok = task.with_overrides(evaluation={"hold": {"force_factor": 2.0}})
    assert ok.config["evaluation"]["hold"] == {"force_factor": 2.0}


def test_hand_gains_from_hand_toml_or_defaults_said_once(tmp_path):
    folder = tmp_path / "parallel_gripper"
    shutil.copytree(load_hand("parallel_gripper").folder, folder)
    manifest = folder / "hand.toml"
    text = manifest.read_text()
    manifest.write_text(text[:text.index("[hold]")])  # the shipped table removed: a hand without one
    hand = load_hand(folder)
    from graspbench.physics import hold

    hold._WARNED.discard(hand.name)
    with pytest.warns(RuntimeWarning, match="no \\[hold\\] table"):
        assert hand_hold_gains(hand) == HandHoldGains()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        hand_hold_gains(hand)  # said once
    manifest.write_text(manifest.read_text() + "\n[hold]\nkp_slide = 500.0\nforce_slide = 10.0\n")
    g = hand_hold_gains(load_hand(folder))
    assert (g.kp_slide, g.force_slide, g.kp_hinge) == (500.0, 10.0, HandHoldGains().kp_hinge)
    assert "hand.toml [hold]" in g.source
    manifest.write_text(manifest.read_text() + "kp_slid = 1.0\n")
    with pytest.raises(HoldError, match="hand.toml \\[hold\\].*'kp_slid'"):
        hand_hold_gains(load_hand(folder))


@pytest.mark.parametrize("name", ["shadow_hand_right", "leap_hand_right", "robotiq_2f85", "parallel_gripper"])
def test_shipped_hands_state_their_servos_and_stay_stable(name):
    """Every shipped hand but ARMAR-III (the documented defaults are its) states its servos in
    hand.toml [hold] (no warning); a power grasp of a small box with them runs without divergence and
    keeps the object's kinetic energy that of cm/s motion."""
    hand = load_hand(name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = hand_hold_gains(hand)
    assert g.source == "hand.toml [hold]" and g != replace(HandHoldGains(), source=g.source)
    hand, obj, scene, T, closing = power_grasp(name, "box", [0.02, 0.02, 0.02])
    tester = HoldTester(hand, obj, HoldConfig(), kinematic=scene)
    assert tester.gains == g
    r = tester.test(T, closing.q)
    assert r.failure == "" and r.max_kinetic_energy < 0.5 * tester.mass * 0.5 ** 2
