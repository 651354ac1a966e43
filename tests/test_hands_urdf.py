"""URDF hands built in the test: a two-finger gripper whose links are STL meshes (made with trimesh)
and whose outer links follow the inner ones through URDF `<mimic>` tags.

- content hash: the same hand in two folders hashes the same (no absolute path in the hashed text);
  a changed mesh byte changes it (issue 22, point 6);
- `<mimic joint multiplier offset>` is a coupling: the outer links follow in the reference loop and in
  the closing engine alike, and both give the same joints (issue 22, point 9b).
"""

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from graspbench.errors import SpecError
from graspbench.hands import load_hand
from graspbench.hands.couplings import follow_value
from graspbench.hands.registry import hand_hash, model_text
from graspbench.sim.closing import close_hand
from graspbench.sim.engine import ClosingEngine
from graspbench.sim.scene import HandScene, primitive_object
from graspbench.transforms import make_pose

MULTIPLIER, OFFSET = 0.5, 0.05  # the outer joint: q_dist = 0.5·q_prox + 0.05 (rad)
BALL_RADIUS = 0.015  # m
BALL_IN_BASE = (0.0, 0.0, 0.08)  # m, base frame: between the fingers, level with the outer links
# the compiled `follow` evaluates y0 + (c0 + dx·(c1 + ...)) with y0 = x0 = 0, the test m·q + o: rounding only
_FOLLOW_TOL = 1e-12  # rad


def _link(name: str, mesh: str | None) -> str:
    geometry = (f'<mesh filename="meshes/{mesh}"/>' if mesh else '<box size="0.01 0.01 0.05"/>')
    return f"""  <link name="{name}">
    <collision><origin xyz="0 0 0.025"/><geometry>{geometry}</geometry></collision>
  </link>
"""


def _finger(side: str, y: float, axis: str, mesh: bool, mimic: bool) -> str:
    mimic_tag = (f'<mimic joint="{side}_prox_joint" multiplier="{MULTIPLIER}" offset="{OFFSET}"/>' if mimic else "")
    return (_link(f"{side}_prox", "proximal.stl" if mesh else None) + _link(f"{side}_dist", "distal.stl" if mesh else None)
            + f"""  <joint name="{side}_prox_joint" type="revolute">
    <parent link="base_link"/><child link="{side}_prox"/><origin xyz="0 {y} 0.01"/><axis xyz="{axis}"/>
    <limit lower="0" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="{side}_dist_joint" type="revolute">
    <parent link="{side}_prox"/><child link="{side}_dist"/><origin xyz="0 0 0.05"/><axis xyz="{axis}"/>
    <limit lower="0" upper="1.5" effort="1" velocity="1"/>{mimic_tag}
  </joint>
""")


def gripper_urdf(*, mesh: bool = True, mimic: bool = True) -> str:
    """Left finger at y = +0.04 closing about +x (towards -y), right finger mirrored; each an inner
    and an outer link of 10 x 10 x 50 mm."""
    return ('<?xml version="1.0"?>\n<robot name="mimic_gripper">\n'
            '  <link name="base_link">\n    <collision><geometry><box size="0.1 0.02 0.02"/></geometry></collision>\n'
            '  </link>\n' + _finger("left", 0.04, "1 0 0", mesh, mimic) + _finger("right", -0.04, "-1 0 0", mesh, mimic)
            + "</robot>\n")


HAND_TOML = """name = "mimic_gripper"
description = "two fingers, inner + outer link each; the outer joints mimic the inner ones (test hand)"
urdf = "gripper.urdf"
base_body = "base_link"
gcp_site = "gcp"
tcp_site = "gcp"
static_links = ["base_link"]

[[actors]]
name = "left"
joints = ["left_prox_joint"]

[[actors]]
name = "right"
joints = ["right_prox_joint"]

[sites.gcp]
body = "base_link"
pos = [0.0, 0.0, 0.08]
"""


def write_gripper(folder: Path, *, mesh: bool = True, mimic: bool = True, toml: str = HAND_TOML) -> Path:
    """The hand folder: hand.toml, gripper.urdf and (with `mesh`) meshes/{proximal,distal}.stl."""
    folder.mkdir(parents=True)
    if mesh:
        (folder / "meshes").mkdir()
        box = trimesh.creation.box(extents=(0.01, 0.01, 0.05))
        box.export(folder / "meshes" / "proximal.stl")
        box.export(folder / "meshes" / "distal.stl")
    (folder / "gripper.urdf").write_text(gripper_urdf(mesh=mesh, mimic=mimic))
    (folder / "hand.toml").write_text(toml)
    return folder


# ---------------------------------------------------------------------- content hash (point 6)
def test_urdf_mesh_hand_hash_is_the_same_in_two_folders(tmp_path):
    a = write_gripper(tmp_path / "checkout_a" / "mimic_gripper")
    b = tmp_path / "elsewhere" / "deeper" / "mimic_gripper"
    shutil.copytree(a, b)
    hand_a, hand_b = load_hand(a), load_hand(b)
    assert hand_a.source_kind == "urdf"
    text = model_text(hand_a)
    assert 'file="meshes/proximal.stl"' in text and str(tmp_path) not in text
    assert hand_hash(hand_a) == hand_hash(hand_b)


def test_urdf_mesh_hand_hash_changes_with_a_mesh_byte(tmp_path):
    folder = write_gripper(tmp_path / "mimic_gripper")
    before = hand_hash(load_hand(folder))
    stl = folder / "meshes" / "distal.stl"
    data = bytearray(stl.read_bytes())
    data[96] ^= 1  # binary STL: 80-byte header, count, first normal (12 bytes); the lowest byte of vertex 1's x
    stl.write_bytes(bytes(data))
    assert hand_hash(load_hand(folder)) != before


# ---------------------------------------------------------------------- <mimic> (point 9b)
def test_mimic_becomes_a_coupling(tmp_path):
    hand = load_hand(write_gripper(tmp_path / "mimic_gripper"))
    by_joint = {c.joint: c for c in hand.couplings}
    assert set(by_joint) == {"left_dist_joint", "right_dist_joint"}
    c = by_joint["left_dist_joint"]
    assert c.driver == "left_prox_joint" and c.root == "left_prox_joint"
    assert c.polycoef == (OFFSET, MULTIPLIER, 0.0, 0.0, 0.0) and "mimic_left_dist_joint" in c.origin
    assert follow_value(c, 0.4) == pytest.approx(MULTIPLIER * 0.4 + OFFSET, abs=_FOLLOW_TOL)


def _ball_scene(hand):
    scene = HandScene(hand, primitive_object("sphere", [BALL_RADIUS], name="ball"))
    scene.set_base_pose(make_pose(t=-np.array(BALL_IN_BASE)))
    return scene


def _outer_values(scene, hand, q) -> dict[str, float]:
    """The outer joints' qpos (rad) with the actor joints at `q`."""
    scene.set_joints(q)
    m = scene.model
    out = {}
    for c in hand.couplings:
        jid = next(j for j in range(m.njnt) if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j).endswith(c.joint))
        out[c.joint] = float(scene.data.qpos[m.jnt_qposadr[jid]])
    return out


def test_mimic_outer_links_follow_in_the_naive_loop_and_the_engine(tmp_path):
    hand = load_hand(write_gripper(tmp_path / "mimic_gripper"))
    scene = _ball_scene(hand)
    naive = close_hand(scene, method="naive")
    eng = ClosingEngine.of(scene)
    scene = _ball_scene(hand)
    a = scene.root_qadr
    engine = eng.result(eng.close(roots=scene.data.qpos[a:a + 7].copy()[None], q0=hand.open_q), 0)
    assert not naive.initial_collision
    np.testing.assert_array_equal(engine.q, naive.q)  # one compiled `follow` for both: exact
    assert engine.touching_links == naive.touching_links
    assert naive.q.min() > 0.1, naive.q  # the fingers closed onto the ball
    outer = _outer_values(scene, hand, naive.q)
    for side, q_prox in zip(("left", "right"), naive.q):
        assert outer[f"{side}_dist_joint"] == pytest.approx(MULTIPLIER * q_prox + OFFSET, abs=_FOLLOW_TOL)
    # the outer links do the holding: they are what touches the ball
    assert {"left_dist", "right_dist"} <= naive.touching_links, naive.touching_links


def test_mimic_gripper_engine_equals_the_naive_loop_over_displaced_balls(tmp_path):
    """20 ball placements (seed 7): shifted up to 15 mm and turned about the base's z, the engine's
    batch against the reference, closing by closing (joints exact: one compiled `follow`)."""
    hand = load_hand(write_gripper(tmp_path / "mimic_gripper"))
    scene = _ball_scene(hand)
    eng = ClosingEngine.of(scene)
    rng = np.random.default_rng(7)
    roots, naive = [], []
    for _ in range(20):
        angle = rng.uniform(-np.pi, np.pi)
        R = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
        scene.set_base_pose(make_pose(R, -(R @ np.array(BALL_IN_BASE)) + rng.uniform(-0.015, 0.015, 3)))
        a = scene.root_qadr
        roots.append(scene.data.qpos[a:a + 7].copy())
        naive.append(close_hand(scene, method="naive"))
    batch = eng.close(roots=np.array(roots))
    moved = 0
    for i, ref in enumerate(naive):
        got = eng.result(batch, i)
        assert got.initial_collision == ref.initial_collision, i
        np.testing.assert_array_equal(got.q, ref.q, err_msg=f"placement {i}")
        assert got.touching_links == ref.touching_links, f"placement {i}: {got.touching_links ^ ref.touching_links}"
        moved += bool(not ref.initial_collision and ref.q.max() > 0.1)
    assert moved >= 10, moved  # most placements close the fingers (the comparison is not of idle hands)


def test_without_mimic_the_outer_joints_stay_open(tmp_path):
    """The control: the same gripper without <mimic> has no couplings (its outer joints stay at 0)."""
    hand = load_hand(write_gripper(tmp_path / "plain_gripper", mimic=False))
    assert hand.couplings == ()


def test_mimic_and_a_manifest_coupling_of_the_same_joint_is_named(tmp_path):
    toml = HAND_TOML + '\n[[couplings]]\njoint = "left_dist_joint"\ndriver = "left_prox_joint"\npolycoef = [0, 1]\n'
    folder = write_gripper(tmp_path / "twice", toml=toml)
    with pytest.raises(SpecError) as e:
        load_hand(folder)
    msg = str(e.value)
    assert "twice/hand.toml" in msg and "left_dist_joint" in msg and "coupled twice" in msg and "mimic" in msg
