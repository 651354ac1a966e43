"""Example-grasp pictures of an evaluation: which records to show, and the grid of depth images with the
predicted and executed grasps, each with the hand closed on the object below it (`examples.png`).

Reads evaluation records (see `graspbench.report` for their keys) and renders; nothing here computes a
score.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from graspbench.report import _finite


def pick_examples(records: list[dict], per_object: int = 1, max_panels: int = 19) -> list[dict]:
    """Records worth showing, per object in first-appearance order: a valid grasp AVPP moved if there is
    one (it shows both poses), else a valid one, else an ok one, else any; lowest sample index first, so
    the choice is deterministic and not cherry-picked by score."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(str(r["object"]), []).append(r)

    def rank(r: dict) -> tuple[int, int]:
        ok = r.get("status", "ok") == "ok"
        valid = ok and bool(r.get("valid"))
        cat = 0 if valid and r.get("avpp_needed") else 1 if valid else 2 if ok else 3
        return cat, int(r.get("sample_index", 0))

    picks: list[dict] = []
    for recs in groups.values():
        picks += sorted(recs, key=rank)[:per_object]
    return picks[:max_panels]


def _panel_title(r: dict) -> str:
    head = f"{r['object']} #{int(r.get('sample_index', 0))}"
    if r.get("status", "ok") != "ok":
        return f"{head}: failed\n{str(r.get('reason', ''))[:40]}"
    if not r.get("valid"):
        return f"{head}: invalid\n{str(r.get('reason', ''))[:40]}"
    avpp = f", AVPP {1000 * _finite(r.get('avpp_distance')):.0f} mm" if r.get("avpp_needed") else ""
    return (f"{head}: valid{avpp}\nFC rate {100 * _finite(r.get('robustness')):.0f}%, "
            f"quality {_finite(r.get('quality')):.2f}")


def _draw_grasp(ax, camera, T, axis, *, length: float, colour: str, dashed: bool) -> None:
    """The GCP (dot) and the approach arrow from `length` behind it, projected into the image."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return
    p0 = T[:3, 3]
    a = T[:3, :3] @ axis
    back = p0 - length * a
    if p0[2] <= 1e-6 or back[2] <= 1e-6:
        return  # behind the camera: nothing sensible to draw
    uv0, uvb = camera.project(np.stack([p0, back]))
    alpha = 0.6 if dashed else 1.0
    ax.annotate("", xy=uv0, xytext=uvb, arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.8, alpha=alpha,
                                                         linestyle="--" if dashed else "-"))
    ax.plot(*uv0, "o", color="orange" if not dashed else "none", markersize=6 if not dashed else 7,
            markeredgecolor="black" if not dashed else "orange", alpha=alpha)


# Points (at 100 dpi): the captions stay readable where the site shows the grid at 1,400 px.
CAPTION_FONTSIZE = 11


def draw_examples(records: list[dict], out: Path, *, camera, depth_of: Callable[[dict], np.ndarray],
                  hand_axis=(0.0, 0.0, 1.0), per_object: int = 1, max_panels: int = 19,
                  scene_image_of: Callable[[dict], np.ndarray] | None = None,
                  axis_length: float = 0.06) -> Path:
    """A PNG grid (up to 5 columns) of example grasps: per picked record the depth image (grey, near =
    light, background black, as `dataset.draw_sample`) with the method's prediction (dashed, hollow dot)
    and the executed grasp after AVPP (solid arrow, orange dot); with `scene_image_of`, a row below each
    with that picture (the hand on the object). A panel whose picture fails says so instead."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from graspbench.viz import save_figure

    picks = pick_examples(records, per_object, max_panels)
    axis = np.asarray(hand_axis, dtype=np.float64)
    n = max(len(picks), 1)
    ncols = min(5, n)
    grid_rows = math.ceil(n / ncols)
    per = 2 if scene_image_of is not None else 1
    fig, axes = plt.subplots(grid_rows * per, ncols, figsize=(max(3.2 * ncols, 5.0), 3.5 * grid_rows * per),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    cmap = matplotlib.colormaps["gray_r"].with_extremes(bad="black")
    for i, r in enumerate(picks):
        row, col = divmod(i, ncols)
        ax = axes[row * per, col]
        ax.set_title(_panel_title(r), fontsize=CAPTION_FONTSIZE)
        try:
            depth = np.asarray(depth_of(r), dtype=np.float64)
        except Exception as exc:  # a picture is never worth losing the report
            warnings.warn(f"draw_examples: no depth image for {r.get('object')} #{r.get('sample_index')}: {exc}")
            ax.text(0.5, 0.5, "no depth image", ha="center", va="center", transform=ax.transAxes)
            continue
        fg = depth > 0
        lo, hi = (float(depth[fg].min()), float(depth[fg].max())) if fg.any() else (0.0, 1.0)
        ax.imshow(np.ma.masked_where(~fg, depth), cmap=cmap, vmin=lo - 0.02, vmax=hi + 0.01,
                  extent=(0, camera.width, camera.height, 0), interpolation="nearest")
        ax.set_xlim(0, camera.width)
        ax.set_ylim(camera.height, 0)
        # The executed grasp first, so the prediction's dashed arrow stays visible where AVPP moved it along itself.
        if r.get("T_cam_gcp") is not None:
            _draw_grasp(ax, camera, r["T_cam_gcp"], axis, length=axis_length, colour="deepskyblue", dashed=False)
        if r.get("T_cam_pred") is not None:
            _draw_grasp(ax, camera, r["T_cam_pred"], axis, length=axis_length, colour="violet", dashed=True)
        if scene_image_of is not None:
            sax = axes[row * per + 1, col]
            if r.get("T_cam_gcp") is None:  # the method failed: there is no grasp to show
                sax.text(0.5, 0.5, "no grasp (method failed)", ha="center", va="center", transform=sax.transAxes)
                continue
            try:
                sax.imshow(scene_image_of(r))
            except Exception as exc:
                warnings.warn(f"draw_examples: no scene picture for {r.get('object')} #{r.get('sample_index')}: {exc}")
                sax.text(0.5, 0.5, "no scene picture", ha="center", va="center", transform=sax.transAxes)
    if not picks:
        axes[0, 0].text(0.5, 0.5, "no records", ha="center", va="center", transform=axes[0, 0].transAxes)
    fig.tight_layout()
    fig.text(0.5, 0.0, "dashed violet, hollow dot: the method's grasp (before AVPP)\nblue arrow, orange dot: the "
             f"executed grasp after AVPP (arrow: approach, {100 * axis_length:.0f} cm)", ha="center", va="top",
             fontsize=CAPTION_FONTSIZE)
    return save_figure(fig, out, bbox_inches="tight", pad_inches=0.1)  # the legend below the grid stays whole


def render_grasp_on_object(hand_name: str, object_name: str, T_obj_gcp, q=None, *, size: int = 320,
                           hand_axis=None) -> np.ndarray:
    """`(size, size, 3) uint8`: the hand at `T_obj_gcp` (object frame) with joints `q` (None: open) on
    the object, seen from the side of its approach where the hand leaves the object in sight
    (`graspbench.viz.grasp_view`, as `grasp_db.render_grasp`)."""
    from graspbench.hands import load_hand
    from graspbench.objects import load_object
    from graspbench.sim.scene import HandScene
    from graspbench.viz import grasp_view, snapshot

    hand = load_hand(hand_name)
    asset = load_object(object_name)
    T = np.asarray(T_obj_gcp, dtype=np.float64)
    scene = HandScene(hand, asset.mjcf_model(), visual=True)
    scene.set_gcp_pose(T)
    scene.set_joints(hand.open_q if q is None else np.asarray(q, dtype=np.float64))
    scene.forward()
    view = grasp_view(scene.model, scene.data, scene.model.geom_bodyid[scene.object_geoms], T,
                      hand.approach_axis if hand_axis is None else hand_axis, asset.bounds)
    return snapshot(scene.model, scene.data, **view, width=size, height=size, show_groups=(1, 2))


def scene_image_from_record(hand_name: str, q_of: Callable[[dict], Any] | None = None,
                            size: int = 320) -> Callable[[dict], np.ndarray]:
    """A `scene_image_of` for `draw_examples`: the executed grasp (T_cam_obj⁻¹ · T_cam_gcp) on the
    record's object, joints from `q_of(record)` (default: the record's "q" if any, else open)."""

    def image(r: dict) -> np.ndarray:
        T_cam_obj = np.asarray(r["T_cam_obj"], dtype=np.float64)
        T_obj_gcp = np.linalg.inv(T_cam_obj) @ np.asarray(r["T_cam_gcp"], dtype=np.float64)
        q = q_of(r) if q_of is not None else r.get("q")
        return render_grasp_on_object(hand_name, str(r["object"]), T_obj_gcp, q, size=size)

    return image
