"""A picture of one dataset sample with its label (like Figs. 3 and 6 of Schmidt et al.)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from graspbench.dataset.reader import Dataset


# ---------------------------------------------------------------------- pictures
def draw_sample(path: str | Path, index: int, out: str | Path, axis_length: float = 0.06) -> Path:
    """A PNG of sample `index`: the depth image (grey, near = light) and the same image with the selected
    grasp drawn in — the GCP position (dot), its approach axis (arrow, `axis_length` m from the GCP) and
    the GCP's x/y axes, projected with the dataset's camera — like Figs. 3 and 6 of Schmidt et al.
    Written atomically; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = Dataset(path)
    s = ds.get(index)
    cam = ds.camera
    depth = s["depth"]
    T = s["label_pose"]
    a = T[:3, :3] @ np.asarray(ds.manifest["hand"]["approach_axis"], dtype=np.float64)
    p0 = T[:3, 3]
    img = np.ma.masked_where(depth <= 0, depth)
    lo, hi = (float(depth[depth > 0].min()), float(depth[depth > 0].max())) if (depth > 0).any() else (0.0, 1.0)
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="black")
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 5.4))
    for ax in axes:
        ax.imshow(img, cmap=cmap, vmin=lo - 0.02, vmax=hi + 0.01, extent=(0, cam.width, cam.height, 0),
                  interpolation="nearest")
        ax.set_xlim(0, cam.width)
        ax.set_ylim(cam.height, 0)
        ax.set_xticks([])
        ax.set_yticks([])
    ax = axes[1]
    uv0 = cam.project(p0[None])[0]
    # The hand's approach: an arrow from `axis_length` behind the GCP (where the hand comes from) to it.
    back = cam.project((p0 - axis_length * a)[None])[0]
    ax.annotate("", xy=uv0, xytext=back, arrowprops=dict(arrowstyle="-|>", color="deepskyblue", lw=2.5))
    for col, vec in (("tab:red", T[:3, 0]), ("tab:green", T[:3, 1])):
        uv1 = cam.project((p0 + 0.5 * axis_length * vec)[None])[0]
        ax.annotate("", xy=uv1, xytext=uv0, arrowprops=dict(arrowstyle="-|>", color=col, lw=1.2))
    ax.plot(*uv0, "o", color="orange", markersize=7, markeredgecolor="black")
    lab = s["label"]
    axes[0].set_title(f"{s['object']} #{s['sample_index']} — depth {lo:.3f}–{hi:.3f} m", fontsize=10)
    ax.set_title(f"grasp {s['grasp_index']} (penalty {s['penalty']:.2f}): GCP ({lab[0] * 1000:.0f}, "
                 f"{lab[1] * 1000:.0f}, {lab[2] * 1000:.0f}) mm\nrpy ({math.degrees(lab[3]):.0f}°, "
                 f"{math.degrees(lab[4]):.0f}°, {math.degrees(lab[5]):.0f}°); blue: approach (6 cm), red/green: GCP x/y",
                 fontsize=9)
    fig.tight_layout()
    from graspbench.viz import save_figure

    return save_figure(fig, out)
