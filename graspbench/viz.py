"""Pictures a person would rather look at: offscreen MuJoCo snapshots of scenes, composed with matplotlib.

Rendering goes through EGL (Mesa's software renderer on CPU machines) or OSMesa; `graspbench/__init__`
sets `MUJOCO_GL` before MuJoCo is imported.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np


def snapshot(model: mujoco.MjModel, data: mujoco.MjData, *, lookat, distance: float, azimuth: float,
             elevation: float, width: int = 480, height: int = 480, show_groups=(0, 1, 2)) -> np.ndarray:
    """An RGB picture `(height, width, 3) uint8` of the current state from a free camera."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    mujoco.mj_forward(model, data)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    for g in show_groups:
        opt.geomgroup[g] = 1
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera=cam, scene_option=opt)
        return renderer.render().copy()


#: The views `grasp_view` tries, in order: (azimuth offset from the side of the approach, elevation), degrees.
GRASP_VIEWS = ((0.0, -25.0), (180.0, -25.0), (90.0, -25.0), (-90.0, -25.0),
               (0.0, 25.0), (180.0, 25.0), (90.0, 25.0), (-90.0, 25.0))
#: `grasp_view` keeps the first view while at least this share of its rays reaches the object first.
VISIBLE_ENOUGH = 0.5


def camera_position(view: dict) -> np.ndarray:
    """`(3,)` m, world: where MuJoCo's free camera of `view` (lookat, distance, azimuth and elevation in
    degrees, as `snapshot` takes them) is (mjv_updateCamera: lookat − distance · forward)."""
    az, el = np.radians(view["azimuth"]), np.radians(view["elevation"])
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return np.asarray(view["lookat"], dtype=np.float64) - float(view["distance"]) * forward


def visible_share(model: mujoco.MjModel, data: mujoco.MjData, object_bodies, view: dict, bounds,
                  show_groups=(1, 2)) -> float:
    """The share of rays from `view`'s camera to 9 points inside the object's box (`bounds`: ((3,), (3,))
    m, world; its centre and the corners of the box shrunk to 40 %) that hit a geom of `object_bodies`
    first (`mj_ray` over the geoms of `show_groups`); a ray that hits nothing before its point is not
    counted, and 1.0 when none is. Poses must be current (mj_forward or mj_kinematics)."""
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    centre, half = (lo + hi) / 2, 0.4 * (hi - lo) / 2
    targets = [centre] + [centre + half * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    groups = np.zeros(6, dtype=np.uint8)
    for g in show_groups:
        groups[g] = 1
    bodies = {int(b) for b in object_bodies}
    cam = camera_position(view)
    geomid = np.zeros(1, dtype=np.int32)
    seen = hidden = 0
    for p in targets:
        x = mujoco.mj_ray(model, data, cam, p - cam, groups, 1, -1, geomid)  # hit at cam + x (p - cam)
        if x < 0 or x > 1.0:
            continue  # nothing in front of this point
        if int(model.geom_bodyid[geomid[0]]) in bodies:
            seen += 1
        else:
            hidden += 1
    return 1.0 if seen + hidden == 0 else seen / (seen + hidden)


def grasp_view(model: mujoco.MjModel, data: mujoco.MjData, object_bodies, T_obj_gcp, approach_axis, bounds,
               show_groups=(1, 2)) -> dict:
    """The free camera (`snapshot`'s lookat, distance, azimuth, elevation) for a picture of a grasp.

    The first view is the one every grasp picture used: from the side of the approach (perpendicular to
    the approach and the world's z), 25° from above, looking at a point 60 % of the way from the GCP to
    the object's centre, from 2.4 × (half the object's box diagonal + 0.1 m). A large hand (the Shadow
    hand's forearm) can fill that view or hold the camera inside it, so the view is kept only while its
    `visible_share` is at least VISIBLE_ENOUGH; otherwise the first of GRASP_VIEWS that shows the most.

    T_obj_gcp: (4, 4) the GCP pose in the world (= object) frame, m. approach_axis: (3,) the hand's
    approach in the GCP frame. bounds: ((3,), (3,)) the object's box, m, world frame. object_bodies: the
    object's body ids. The scene's poses must be current."""
    T = np.asarray(T_obj_gcp, dtype=np.float64)
    a = T[:3, :3] @ np.asarray(approach_axis, dtype=np.float64)
    side = np.cross(a, [0.0, 0.0, 1.0])
    if np.linalg.norm(side) < 1e-3:
        side = np.array([1.0, 0.0, 0.0])
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    lookat = 0.6 * (lo + hi) / 2 + 0.4 * T[:3, 3]
    distance = 2.4 * (float(np.linalg.norm(hi - lo)) / 2 + 0.1)
    azimuth0 = float(np.degrees(np.arctan2(side[1], side[0])))
    best, best_share = None, -1.0
    for k, (d_az, el) in enumerate(GRASP_VIEWS):
        view = {"lookat": lookat, "distance": distance, "azimuth": azimuth0 + d_az, "elevation": el}
        share = visible_share(model, data, object_bodies, view, (lo, hi), show_groups)
        if k == 0 and share >= VISIBLE_ENOUGH:
            return view
        if share > best_share:
            best, best_share = view, share
    return best


def save_panels(path: str | Path, images, titles, suptitle: str | None = None) -> Path:
    """Save images side by side with titles as one PNG (atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(images), figsize=(4.2 * len(images), 4.6))
    axes = np.atleast_1d(axes)
    for ax, img, title in zip(axes, images, titles):
        ax.imshow(img)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    if suptitle:
        fig.suptitle(suptitle, fontsize=12)
    fig.tight_layout()
    return save_figure(fig, path, bbox_inches="tight", pad_inches=0.08)  # two-line titles stay whole


def save_figure(fig, path: str | Path, **savefig_kwargs) -> Path:
    """Write a matplotlib figure as PNG atomically (never a half-written picture) and close it."""
    import io

    import matplotlib.pyplot as plt

    from graspbench.io import atomic_write_bytes

    buf = io.BytesIO()
    savefig_kwargs.setdefault("dpi", 100)
    fig.savefig(buf, format="png", **savefig_kwargs)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


# A method's colour in every plot: a fixed table for the shipped methods and the paper, else a stable
# hash (CRC-32 of the name, never Python's per-process hash()) into a palette, so adding a method never
# recolours the others.
METHOD_COLOURS: dict[str, str] = {"dcnn": "#1f77b4", "oracle": "#2ca02c", "centroid": "#ff7f0e", "random": "#7f7f7f",
                                  "paper": "#c58a00"}
PALETTE: tuple[str, ...] = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#393b79", "#637939",
                            "#8c6d31", "#843c39", "#7b4173", "#3182bd")


def method_colour(name: str) -> str:
    """The colour (hex) of method `name`: `METHOD_COLOURS`, else `PALETTE[crc32(name) % len(PALETTE)]`."""
    import zlib

    name = str(name)
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return PALETTE[zlib.crc32(name.encode("utf-8")) % len(PALETTE)]
