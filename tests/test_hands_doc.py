"""docs/hands.md, "Step by step, from a MuJoCo Menagerie MJCF", walked on a Menagerie-style model
built here: a root body with its own pose and a <freejoint/>, visual geoms in group 2 and collision
geoms in group 3, a wrist joint that is held, and a J1/J2 tendon coupling."""

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from graspbench.errors import SpecError
from graspbench.hands import load_hand
from graspbench.hands.show import hand_picture
from graspbench.sim import close_hand
from graspbench.hands.show import ball_scene

DOC = Path(__file__).resolve().parent.parent / "docs" / "hands.md"


def _finger(name: str, x: float, sign: int) -> str:
    return f"""
        <body name="{name}_proximal" pos="{x} 0 0.03">
          <joint name="{name}_J2" axis="0 {sign} 0" range="0 1.5"/>
          <geom class="visual" type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
          <geom class="collision" type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>
          <body name="{name}_distal" pos="0 0 0.045">
            <joint name="{name}_J1" axis="0 {sign} 0" range="0 1.5"/>
            <geom class="visual" type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/>
            <geom class="collision" type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/>
          </body>
        </body>"""


MENAGERIE_STYLE = f"""<mujoco model="mini_hand">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="visual"><geom contype="0" conaffinity="0" group="2" rgba="0.2 0.2 0.25 1"/></default>
    <default class="collision"><geom group="3"/></default>
  </default>
  <worldbody>
    <body name="forearm" pos="0 0 0.01" quat="0 1 0 1">
      <freejoint/>
      <geom class="visual" type="cylinder" size="0.02 0.04" pos="0 0 -0.04"/>
      <geom class="collision" type="cylinder" size="0.02 0.04" pos="0 0 -0.04"/>
      <body name="palm" pos="0 0 0.005">
        <joint name="wrist" axis="1 0 0" range="-0.5 0.5"/>
        <geom class="visual" type="box" size="0.055 0.012 0.03" pos="0 0 0.03"/>
        <geom class="collision" type="box" size="0.055 0.012 0.03" pos="0 0 0.03"/>
        <site name="grasp_site" pos="0 0 0.09"/>{_finger("left", -0.05, 1)}{_finger("right", 0.05, -1)}
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="left_J0"><joint joint="left_J2" coef="1"/><joint joint="left_J1" coef="1"/></fixed>
    <fixed name="right_J0"><joint joint="right_J2" coef="1"/><joint joint="right_J1" coef="1"/></fixed>
  </tendon>
  <actuator>
    <position name="left" tendon="left_J0" kp="1"/>
    <position name="right" tendon="right_J0" kp="1"/>
  </actuator>
  <keyframe><key name="home" qpos="0 0 0 1 0 0 0 0 0 0 0 0"/></keyframe>
</mujoco>
"""

MANIFEST = """name = "mini_hand"
mjcf = "mini_hand.xml"
base_body = "palm"
gcp_site = "grasp_site"
tcp_site = "grasp_site"
approach_axis = [0.0, 0.0, 1.0]
static_links = ["forearm"]
power_grasp_center = [0.0, 0.0, 0.099]  # 4 mm above the palm

[[actors]]
name = "left"
joints = ["left_J2"]

[[actors]]
name = "right"
joints = ["right_J2"]
"""


def test_the_doc_names_every_manifest_field():
    from graspbench.hands.spec import _TOP_KEYS

    text = DOC.read_text()
    for key in _TOP_KEYS:
        assert f"`{key}`" in text or f"[[{key}]]" in text or f"[{key}]" in text or f"[{key}." in text, key


def test_adding_a_menagerie_style_hand_step_by_step(tmp_path):
    folder = tmp_path / "mini_hand"
    folder.mkdir()
    # step 1: the model, its licence, the README with provenance
    (folder / "mini_hand.xml").write_text(MENAGERIE_STYLE)
    (folder / "LICENSE").write_text("MIT\n")
    (folder / "README.md").write_text("# mini hand\n\nProvenance: written for this test.\n\nLicense: MIT.\n")
    (folder / "hand.toml").write_text(MANIFEST)
    # step 2: what load_hand names, in the order the doc lists it
    with pytest.raises(SpecError, match=r"free joint.*remove it"):
        load_hand(folder)
    xml = re.sub(r"\n\s*<freejoint/>", "", MENAGERIE_STYLE)
    (folder / "mini_hand.xml").write_text(xml)
    with pytest.raises(SpecError, match="does not compile"):  # the keyframe still has the free joint's qpos
        load_hand(folder)
    xml = re.sub(r"\n\s*<keyframe>.*</keyframe>", "", xml, flags=re.S)
    (folder / "mini_hand.xml").write_text(xml)
    with pytest.raises(SpecError, match=r"body 'palm'.*collision geometry.*'wrist'.*static_links"):
        load_hand(folder)
    (folder / "hand.toml").write_text(MANIFEST.replace('static_links = ["forearm"]', 'static_links = ["forearm", "palm"]'))
    hand = load_hand(folder)
    # step 3: the couplings read from the tendons, the visual groups, the frames
    assert {c.joint: c.driver for c in hand.couplings} == {"left_J1": "left_J2", "right_J1": "right_J2"}
    assert hand.visual_groups == (2,)
    assert hand.links == ("forearm", "palm", "left_proximal", "left_distal", "right_proximal", "right_distal")
    # step 4: hands show; the picture and the closing around the ball
    path, summary = hand_picture(str(folder), tmp_path / "mini_hand.png")
    assert path.is_file() and path.stat().st_size > 10_000
    assert "fingers touching: left, right" in summary, summary
    scene = ball_scene(hand)
    mujoco.mj_kinematics(scene.model, scene.data)
    np.testing.assert_allclose(scene.site_pose("grasp_site")[:3, 3],
                               -np.array(hand.power_grasp_center) + hand.site_pose_in_base("grasp_site")[:3, 3],
                               atol=1e-9)
    r = close_hand(scene)
    assert {"left", "right"} == set(r.touching_actors)
    # a centre inside the palm is named
    (folder / "hand.toml").write_text(MANIFEST.replace('static_links = ["forearm"]', 'static_links = ["forearm", "palm"]')
                                      .replace("[0.0, 0.0, 0.099]", "[0.0, 0.0, 0.03]"))
    with pytest.raises(SpecError, match=r"power_grasp_center: the open hand already penetrates .*palm"):
        hand_picture(str(folder), tmp_path / "bad.png")
