"""The open hand when a joint's range excludes 0 (issue 22, point 9a), on a small MJCF hand built here:
a palm and an Allegro-style thumb rotation with range [0.263, 1.396] rad.

The rule (docs/hands.md, "The open hand"): an actor joint opens at 0, or at the limit nearest 0 when
its range excludes 0; a joint that would close out of its range from there, or a held joint whose
reference value lies outside its range, is an error naming hand.toml, the joint and its range.
"""

import numpy as np
import pytest

from graspbench.cli import main
from graspbench.errors import SpecError
from graspbench.hands import load_hand
from graspbench.sim.closing import close_hand
from graspbench.sim.engine import ClosingEngine
from graspbench.sim.scene import HandScene, primitive_object
from graspbench.transforms import make_pose

LO, HI = 0.263, 1.396  # rad: the thumb rotation's range (Allegro)
BALL_RADIUS = 0.02  # m
BALL_IN_BASE = (0.0, 0.0, 0.035)  # m, palm frame: in the thumb's path, clear of it at 0.263 rad


def thumb_mjcf(lo=LO, hi=HI, held: str = "") -> str:
    """A palm (80 x 80 x 20 mm box) with a thumb capsule hinged at its +x edge; the thumb swings over
    the palm (towards -x) as its angle grows. `held`: an extra body line (a joint nothing drives)."""
    return f"""<mujoco model="thumb_hand">
  <compiler angle="radian"/>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.04 0.04 0.01"/>
      <site name="gcp" pos="0 0 0.035"/>
      <body name="thumb" pos="0.04 0 0.01">
        <joint name="thumb_rot" type="hinge" axis="0 -1 0" range="{lo} {hi}"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.05" size="0.008"/>
      </body>{held}
    </body>
  </worldbody>
</mujoco>
"""


def thumb_toml(direction=1, preshape="") -> str:
    return f"""name = "thumb_hand"
mjcf = "hand.xml"
base_body = "palm"
gcp_site = "gcp"
tcp_site = "gcp"
static_links = ["palm"]

[[actors]]
name = "thumb"
joints = ["thumb_rot"]
directions = [{direction}]
{preshape}"""


def write_hand(folder, xml=None, toml=None):
    folder.mkdir(parents=True)
    (folder / "hand.xml").write_text(xml or thumb_mjcf())
    (folder / "hand.toml").write_text(toml or thumb_toml())
    return folder


def _ball_scene(hand):
    scene = HandScene(hand, primitive_object("sphere", [BALL_RADIUS], name="ball"))
    scene.set_base_pose(make_pose(t=-np.array(BALL_IN_BASE)))
    return scene


def test_a_joint_whose_range_excludes_zero_opens_at_the_limit_nearest_zero(tmp_path):
    hand = load_hand(write_hand(tmp_path / "thumb_hand"))
    assert hand.joints[0].open == LO
    np.testing.assert_array_equal(hand.open_q, [LO])
    np.testing.assert_array_equal(hand.preshape_vector(None), [LO])


def test_the_thumb_closes_onto_the_ball_in_the_naive_loop_and_the_engine(tmp_path):
    hand = load_hand(write_hand(tmp_path / "thumb_hand"))
    scene = _ball_scene(hand)
    naive = close_hand(scene, method="naive")
    eng = ClosingEngine.of(scene)
    scene = _ball_scene(hand)
    a = scene.root_qadr
    engine = eng.result(eng.close(roots=scene.data.qpos[a:a + 7].copy()[None]), 0)  # q0 default: the open hand
    assert not naive.initial_collision
    assert LO + 0.05 < naive.q[0] < 0.6, naive.q  # stepped from 0.263 until it met the ball (~0.38 rad)
    assert naive.touching_links == {"thumb"}
    np.testing.assert_array_equal(engine.q, naive.q)
    assert engine.touching_links == naive.touching_links


def test_in_free_space_the_thumb_closes_to_its_upper_limit(tmp_path):
    hand = load_hand(write_hand(tmp_path / "thumb_hand"))
    result = close_hand(HandScene(hand, None), method="naive")
    step = hand.joints[0].step
    assert HI - step < result.q[0] <= HI + 1e-12  # 0.263 + 56 steps of 0.02 rad


def test_a_preshape_that_leaves_the_thumb_out_keeps_it_open(tmp_path):
    hand = load_hand(write_hand(tmp_path / "thumb_hand", toml=thumb_toml(preshape="[preshapes.flat]\njoints = {}\n")))
    np.testing.assert_array_equal(hand.preshape_vector("flat"), [LO])


def test_a_joint_that_would_close_out_of_its_range_is_named(tmp_path):
    folder = write_hand(tmp_path / "thumb_hand", toml=thumb_toml(direction=-1))
    with pytest.raises(SpecError) as e:
        load_hand(folder)
    msg = str(e.value)
    assert "thumb_hand/hand.toml" in msg and "actors[0].directions" in msg and "'thumb_rot'" in msg
    assert "[0.263, 1.396]" in msg and "never move" in msg


def test_a_range_with_zero_at_its_end_closing_outwards_is_named(tmp_path):
    """Range [0, 1.4] closed by decreasing q: the open hand sits at the limit it would close past."""
    folder = write_hand(tmp_path / "thumb_hand", xml=thumb_mjcf(lo=0.0, hi=1.4), toml=thumb_toml(direction=-1))
    with pytest.raises(SpecError, match=r"actors\[0\].directions: joint 'thumb_rot' \(range \[0, 1.4\]\)"):
        load_hand(folder)


def test_a_held_joint_outside_its_range_is_named(tmp_path):
    held = """
      <body name="wrist_flap" pos="-0.04 0 0">
        <joint name="flap" type="hinge" axis="0 1 0" range="0.1 0.5"/>
        <geom type="box" size="0.005 0.005 0.005" contype="0" conaffinity="0"/>
      </body>"""
    folder = write_hand(tmp_path / "thumb_hand", xml=thumb_mjcf(held=held))
    with pytest.raises(SpecError) as e:
        load_hand(folder)
    msg = str(e.value)
    assert "thumb_hand/hand.toml" in msg and "'flap'" in msg and "[0.1, 0.5]" in msg and "reference value 0" in msg


def test_hands_list_shows_the_open_configuration_beside_a_broken_folder(tmp_path, monkeypatch, capsys):
    assets = tmp_path / "assets"
    write_hand(assets / "hands" / "thumb_hand")
    write_hand(assets / "hands" / "wrong_way", toml=thumb_toml(direction=-1).replace('"thumb_hand"', '"wrong_way"'))
    (assets / "objects").mkdir()
    monkeypatch.setenv("GRASPBENCH_ASSETS", str(assets))
    assert main(["hands", "list"]) == 1  # the broken folder: listed with its error, the other one still shown
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("thumb_hand"))
    assert "thumb_rot=0.263" in row
    assert any(line.startswith("wrong_way") and "BROKEN" in line for line in out.splitlines())
    assert "wrong_way/hand.toml: actors[0].directions" in out
