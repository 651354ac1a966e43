"""One view of an object: a random pose in front of the depth camera and its depth image.

The one function that draws the views of training samples (`graspbench.dataset.ObjectSampler`) and of
evaluation samples (`graspbench.benchmark.ObjectEvaluator`), so that the two cannot drift apart:

    view, redraws = draw_view(rng, geom, camera, cfg, renderer)

Per draw (camera frame of `graspbench.render`: x right, y down, z forward, m):

1. the object pose T_cam_obj (`sample_object_pose`): a rotation uniform on SO(3) (a normalised 4-D
   Gaussian quaternion) about the centre of the mesh's bounding box; that centre at depth z uniform in
   [distance − distance_spread, distance + distance_spread]; lateral offset ("in_view", the default)
   uniform over the offsets that keep the projection of the whole mesh (its convex hull vertices, an
   exact test) at least `margin_px` inside the image — a draw where no offset fits is redrawn ("no_fit");
2. the depth image (`graspbench.render.DepthRenderer`), then the task's depth-noise model
   (`[dataset.noise]`, `graspbench.render.DepthNoise`; it draws from the same stream, after the pose,
   and only when enabled);
3. a draw whose image has fewer than `min_pixels` object pixels ("empty") or whose object touches the
   image border ("border") is redrawn and counted.

Everything is drawn from `rng` in this order, so a view is a function of the stream alone: the same
stream gives the same pose and the same (noisy) image in training and in evaluation.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspbench.errors import GraspbenchError
from graspbench.transforms import make_pose, matrix_from_quat_wxyz

REDRAW_REASONS = ("no_fit", "empty", "border")
DEPTH_DEFINITION = ("mean over the images of each image's mean object-pixel depth (m, along the optical axis); "
                    "std_m: their standard deviation; pixel_mean_m: the mean over all object pixels")


class DepthStatError(GraspbenchError, ValueError):
    """An object-depth statistic that cannot be computed or read (graspbench.training_depth)."""


# ---------------------------------------------------------------------- object geometry and poses
@dataclass(frozen=True)
class ObjectGeometry:
    """What pose sampling needs of an object. centre: `(3,) float64`, m, object frame (bounding-box
    centre, the point rotations are about); hull: `(n, 3) float64`, m, convex-hull vertices of the visual
    mesh relative to `centre`; radius: m, largest distance of a hull vertex from `centre`."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    centre: np.ndarray
    hull: np.ndarray
    radius: float
    mesh_sha256: str

    @classmethod
    def from_mesh(cls, name: str, vertices, faces) -> ObjectGeometry:
        import trimesh

        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        hull = np.asarray(trimesh.Trimesh(v, f, process=False).convex_hull.vertices, dtype=np.float64) - centre
        h = hashlib.sha256(np.ascontiguousarray(v).tobytes())
        h.update(np.ascontiguousarray(f).tobytes())
        return cls(name, v, f, centre, hull, float(np.linalg.norm(hull, axis=1).max()), h.hexdigest())

    @classmethod
    def load(cls, name: str) -> ObjectGeometry:
        """The visual mesh of a registered object (no convex decomposition is needed)."""
        from graspbench.objects.asset import build_mesh
        from graspbench.objects.registry import find_spec

        mesh, _ = build_mesh(find_spec(name))
        return cls.from_mesh(name, mesh.vertices, mesh.faces)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """`(3, 3) float64` rotation uniform on SO(3) (Haar): a normalised 4-D standard-normal quaternion."""
    q = rng.standard_normal(4)
    return matrix_from_quat_wxyz(q / np.linalg.norm(q))


def lateral_interval(P: np.ndarray, z: float, camera, margin: float, axis: int) -> tuple[float, float]:
    """Offsets t along camera `axis` (0 = x, 1 = y) that keep every point `P: (n, 3) float64, m` (relative
    to the object centre, camera axes) projected at least `margin` px inside the image when the centre is
    at (…, t, …, z). Exact for a pinhole: u = f·(P_x + t)/(P_z + z) + c is linear in t. Returns (lo, hi);
    lo > hi when no offset fits."""
    Z = P[:, 2] + z
    if np.any(Z <= camera.near):
        return 1.0, -1.0
    size = camera.width if axis == 0 else camera.height
    c = camera.cx if axis == 0 else camera.cy
    f = camera.focal
    lo = np.max((margin - c) * Z / f - P[:, axis])
    hi = np.min((size - margin - c) * Z / f - P[:, axis])
    return float(lo), float(hi)


def sample_object_pose(rng: np.random.Generator, geom: ObjectGeometry, camera, cfg: Any) -> tuple[np.ndarray | None, float]:
    """One draw of the object pose. Returns (T_cam_obj `(4, 4) float64` or None when no lateral offset
    keeps the object in view, the centre's depth z in m). Draws exactly 4 + 1 + 2 numbers from `rng`."""
    R = random_rotation(rng)
    z = cfg.distance + cfg.distance_spread * (2.0 * rng.random() - 1.0)
    u = rng.random(2)
    P = geom.hull @ R.T
    if cfg.lateral == "in_view":
        t = np.zeros(2)
        for axis in (0, 1):
            lo, hi = lateral_interval(P, z, camera, cfg.margin_px, axis)
            if lo > hi:
                return None, z
            t[axis] = lo + (hi - lo) * u[axis]
    elif cfg.lateral == "box":
        t = cfg.lateral_max * (2.0 * u - 1.0)
    else:  # centred
        t = np.zeros(2)
    centre_cam = np.array([t[0], t[1], z])
    return make_pose(R, centre_cam - R @ geom.centre), z



def border_touched(mask: np.ndarray) -> bool:
    """Whether a `(H, W) bool` mask has a pixel in the first/last row or column."""
    return bool(mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


# ---------------------------------------------------------------------- one view
@dataclass
class View:
    """One accepted draw. T_cam_obj: `(4, 4) float64` object frame → camera frame; z: m, depth of the
    bounding-box centre; depth: `(H, W) float32, m` (noise applied when the config has it; 0 =
    background); object_pixels: pixels with depth > 0; redraws: draws rejected before it, per
    REDRAW_REASONS."""

    T_cam_obj: np.ndarray
    z: float
    depth: np.ndarray
    object_pixels: int
    redraws: dict[str, int]


def draw_view(rng: np.random.Generator, geom: ObjectGeometry, camera, cfg: Any, renderer) -> tuple[View | None, dict[str, int]]:
    """Draw views from `rng` until one is accepted (at most `cfg.max_redraws` draws).

    `cfg`: a `graspbench.dataset.SampleConfig` (distance, distance_spread, lateral, lateral_max,
    margin_px, min_pixels, max_redraws, noise); `renderer`: a `DepthRenderer` of `geom`'s mesh.
    Returns (the view, or None when every draw was rejected; the rejected draws per REDRAW_REASONS).
    Callers raise their own error naming the object and sample."""
    redraws = dict.fromkeys(REDRAW_REASONS, 0)
    noise = getattr(cfg, "noise", None)
    noisy = noise is not None and noise.enabled
    for _ in range(cfg.max_redraws):
        T, z = sample_object_pose(rng, geom, camera, cfg)
        if T is None:
            redraws["no_fit"] += 1
            continue
        depth = renderer.render(T)
        if noisy:
            depth = noise.apply(depth, rng)
        mask = depth > 0
        n = int(mask.sum())
        if n < cfg.min_pixels:
            redraws["empty"] += 1
            continue
        if border_touched(mask):
            redraws["border"] += 1
            continue
        return View(T, float(z), depth, n, dict(redraws)), redraws
    return None, redraws


def object_depth_mean(depth) -> float:
    """Mean depth (m) of the object pixels (depth > 0) of one `(H, W)` image, m; NaN when it has none.
    What Z-compensation shifts (`graspbench.execution.z_compensate`) and what a dataset records of its
    images (`graspbench.dataset`, manifest "object_depth")."""
    d = np.asarray(depth)
    v = d[d > 0]
    return float(np.mean(v, dtype=np.float64)) if v.size else float("nan")


# ---------------------------------------------------------------------- the object depth of many views
def depth_sums(depths, unit: float = 1.0) -> dict[str, float]:
    """Additive sums of a stack of images `(n, H, W)` (depth in m, or integers in units of `unit` m, e.g.
    a shard's uint16 at DEPTH_UNIT; 0 = background): images, Σ per-image mean (m), Σ per-image mean² (m²),
    object pixels, Σ pixel depth (m). Images without object pixels are skipped."""
    d = np.asarray(depths)
    d = d.reshape(-1, d.shape[-2] * d.shape[-1])
    pixels = np.count_nonzero(d, axis=1)
    exact = np.issubdtype(d.dtype, np.integer)
    sums = d.sum(axis=1, dtype=np.int64 if exact else np.float64).astype(np.float64) * float(unit)
    keep = pixels > 0
    means = sums[keep] / pixels[keep]
    return {"images": int(keep.sum()), "sum": float(means.sum()), "sum_sq": float((means ** 2).sum()),
            "pixels": int(pixels.sum()), "pixel_sum": float(sums.sum())}


def add_depth_sums(parts) -> dict[str, float]:
    out = {"images": 0, "sum": 0.0, "sum_sq": 0.0, "pixels": 0, "pixel_sum": 0.0}
    for p in parts:
        for k in out:
            out[k] += p[k]
    return out


def depth_summary(sums: dict[str, float], source: dict[str, Any]) -> dict[str, Any]:
    """The statistic (what `training_depth.json` and a manifest's "object_depth" hold) from sums."""
    n = sums["images"]
    if n == 0:
        raise DepthStatError("no image with object pixels: no training depth")
    mean = sums["sum"] / n
    var = max(sums["sum_sq"] / n - mean * mean, 0.0)
    return {"mean_m": mean, "std_m": math.sqrt(var), "images": int(n),
            "pixel_mean_m": sums["pixel_sum"] / sums["pixels"], "definition": DEPTH_DEFINITION, "source": source}
