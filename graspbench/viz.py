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
