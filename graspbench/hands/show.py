"""The `hands show` picture: a hand open, and closed around a 70 mm ball at its power-grasp spot.

The ball sits at the world origin with the hand's base body at `-power_grasp_center` (so the ball's
centre is `power_grasp_center` in the base frame). Before closing, the open hand must not touch the
ball there: `check_power_grasp_center` raises a `SpecError` naming the manifest entry and the links
that touch, and `hands show` says so. The hand is drawn with its manifest's `visual_groups`, from
its `view_direction` (base frame: from the ball towards the camera).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspbench.errors import SpecError
from graspbench.hands.spec import load_hand
from graspbench.sim.closing import close_hand
from graspbench.sim.scene import HandScene, primitive_object
from graspbench.transforms import make_pose
from graspbench.viz import save_panels, snapshot

BALL_RADIUS = 0.035
BALL_VISUAL_GROUP = 2  # `primitive_object` draws its visual geom in group 2


def ball_scene(hand, *, visual: bool = False):
    """A `HandScene` with the 70 mm test ball at the origin and the hand's base at `-power_grasp_center`
    (or the GCP's position in the base frame when the manifest has none), open."""
    centre = np.array(hand.power_grasp_center if hand.power_grasp_center is not None
                      else hand.site_pose_in_base(hand.gcp_site)[:3, 3])
    ball = primitive_object("sphere", [BALL_RADIUS], rgba=(0.9, 0.35, 0.3, 1.0), name="ball")
    scene = HandScene(hand, ball, visual=visual)
    scene.set_base_pose(make_pose(t=-centre))
    return scene


def check_power_grasp_center(hand, scene=None) -> None:
    """Raise `SpecError` (manifest, entry `power_grasp_center`, link names) if the open hand already
    penetrates the 70 mm ball held at the power-grasp centre."""
    scene = scene or ball_scene(hand)
    scene.set_joints(hand.open_q)
    touching = scene.hand_object_collisions(include_static=True)
    if touching:
        raise SpecError(f"{hand.manifest}: power_grasp_center: the open hand already penetrates the 70 mm test "
                        f"ball centred at {list(hand.power_grasp_center or ())} (base frame, m): links "
                        f"{', '.join(touching)}; move the centre away from them")


def hand_picture(name: str, out: str | Path) -> tuple[Path, str]:
    """Render the hand open and closed around a 70 mm ball; return the PNG path and a one-line summary.
    Raises `SpecError` if the open hand already touches the ball (see `check_power_grasp_center`)."""
    hand = load_hand(name)
    scene = ball_scene(hand, visual=True)
    check_power_grasp_center(hand, scene)
    base = scene.base_pose()
    result = close_hand(scene)
    eye = base[:3, :3] @ np.asarray(hand.view_direction)  # from the ball towards the camera, world frame
    eye /= np.linalg.norm(eye)
    azimuth = float(np.degrees(np.arctan2(-eye[1], -eye[0])))
    elevation = float(np.degrees(np.arcsin(np.clip(-eye[2], -1.0, 1.0))))
    view = dict(lookat=np.zeros(3), distance=0.42, azimuth=azimuth, elevation=elevation)
    groups = tuple(sorted(set(hand.visual_groups) | {BALL_VISUAL_GROUP}))
    scene.set_joints(hand.open_q)
    open_img = snapshot(scene.model, scene.data, show_groups=groups, **view)
    scene.set_joints(result.q)
    closed_img = snapshot(scene.model, scene.data, show_groups=groups, **view)
    fingers = ", ".join(sorted(result.touching_actors)) or "none"
    summary = (f"{hand.name}: closed around a 70 mm ball in {result.iterations} iterations; "
               f"{len(result.contacts)} contacts, fingers touching: {fingers}")
    path = save_panels(out, [open_img, closed_img], [f"{hand.name}: open", f"closed around a 70 mm ball\n({fingers})"])
    return path, summary
