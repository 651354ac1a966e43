"""Grasp candidates from one depth image, and what a candidate sees: the inputs of the learned grasp
scorer (`graspbench.model.scorer`, method `dcnn-score`).

A candidate is a GCP pose in the camera frame at the centroid of the visible surface (the centroid
baseline's point), its approach axis along the viewing ray turned by a tilt (none, or `tilt` rad about
the camera's x or y axis) and rolled about the approach axis by one of `rolls` angles spread over a
full turn: `len(TILTS) · rolls` poses (60 by default). AVPP backs each off the depth pixels when it
is executed, as any method's grasp.

What a candidate sees (`height_maps`): the back-projected depth pixels in the candidate's GCP frame,
rasterised on an `n × n` grid over x, y ∈ [−half, half] m of that frame (the hand's palm plane, the
approach axis +z into the object); per cell the nearest surface along the approach, relative to the
nearest surface anywhere in the grid (so a shift along the approach, as AVPP makes, changes nothing),
clipped to [0, depth_range] m and scaled to [0, 1]; empty cells 1 (nothing there), plus an occupancy
channel. `(N, n, n, 2) float32`.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np

from graspbench.transforms import approach_alignment, rotation_about

TILTS = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))


def object_points(depth, camera) -> np.ndarray:
    """`(m, 3) float64` m, camera frame: the object pixels of `depth` back-projected (checked: no NaN,
    at least one object pixel; `graspbench.execution.check_depth`)."""
    from graspbench.execution import check_depth
    from graspbench.render import backproject

    return backproject(check_depth(depth), camera)


@functools.lru_cache(maxsize=16)
def _turns(approach: tuple[float, float, float], rolls: int, tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """The tilts `(len(TILTS), 3, 3)` (camera frame) and the approach alignment times the rolls
    `(rolls, 3, 3)` (GCP frame) of `candidates`: constant for a hand and setting, made once."""
    a = np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    align = approach_alignment(a)
    tilts = np.stack([np.eye(3) if not any(t) else rotation_about(t, tilt) for t in TILTS])
    turns = np.stack([align @ rotation_about(a, 2 * math.pi * r / rolls) for r in range(rolls)])
    return tilts, turns


def candidates(depth, camera, approach=(0.0, 0.0, 1.0), rolls: int = 12, tilt: float = math.radians(25),
               points=None) -> np.ndarray:
    """`depth: (H, W) float32, m` → `(len(TILTS) · rolls, 4, 4) float64` candidate T_cam_gcp (see the
    module docstring), tilt-major: candidate i has tilt i // rolls and roll i % rolls (candidate 0 is
    the centroid baseline's grasp); `approach` `(3,)`: the hand's approach axis (GCP frame); `points`:
    the image's back-projected pixels `(m, 3)` m, camera frame, if already computed (`object_points`)."""
    from graspbench.methods.baselines import viewing_ray_frame

    c = (object_points(depth, camera) if points is None else np.asarray(points)).mean(axis=0)
    tilts, turns = _turns(tuple(float(x) for x in approach), int(rolls), float(tilt))
    R = np.einsum("tij,jk,rkl->tril", tilts, viewing_ray_frame(c), turns).reshape(-1, 3, 3)
    out = np.zeros((len(R), 4, 4))
    out[:, :3, :3], out[:, :3, 3], out[:, 3, 3] = R, c, 1.0
    return out


def height_maps(depth, camera, poses, n: int = 24, half: float = 0.10, depth_range: float = 0.15,
                approach=(0.0, 0.0, 1.0), method: str = "numba", points=None) -> np.ndarray:
    """What each candidate sees: `poses: (N, 4, 4)` T_cam_gcp → `(N, n, n, 2) float32` (see the module
    docstring). `approach`: the hand's approach axis (GCP frame); the grid spans the two GCP axes
    orthogonal to it. `method`: "numba" (the compiled kernel) or "numpy" (the reference it is tested
    against, tests/test_scorer.py); `points`: as for `candidates`."""
    P = object_points(depth, camera) if points is None else np.asarray(points, dtype=np.float64)  # (m, 3) camera frame
    a = np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    A = approach_alignment(a)  # GCP frame with z along the approach
    T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    R = np.ascontiguousarray(T[:, :3, :3] @ A)
    t = np.ascontiguousarray(T[:, :3, 3])
    if method == "numba":
        return _maps_kernel(np.ascontiguousarray(P), R, t, int(n), float(half), float(depth_range))
    if method != "numpy":
        raise ValueError(f"height_maps: method must be 'numba' or 'numpy', got {method!r}")
    out = np.ones((len(T), n, n, 2), np.float32)
    out[..., 1] = 0.0
    for i in range(len(T)):
        Q = (P - t[i]) @ R[i]  # (m, 3) in the approach-aligned GCP frame
        ix = np.floor((Q[:, 0] + half) / (2 * half) * n).astype(np.int64)
        iy = np.floor((Q[:, 1] + half) / (2 * half) * n).astype(np.int64)
        keep = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
        if not keep.any():
            continue
        z = Q[keep, 2]
        z = z - z.min()
        grid = np.full(n * n, np.inf)
        np.minimum.at(grid, iy[keep] * n + ix[keep], z)
        grid = grid.reshape(n, n)
        occ = np.isfinite(grid)
        out[i, ..., 0] = np.where(occ, np.clip(grid, 0.0, depth_range) / depth_range, 1.0)
        out[i, ..., 1] = occ
    return out


@numba.njit(cache=True)
def _maps_kernel(P, R, t, n, half, depth_range):  # pragma: no cover - compiled; tested against the numpy path
    N, m = R.shape[0], P.shape[0]
    out = np.ones((N, n, n, 2), np.float32)
    grid = np.empty(n * n)
    cells = np.empty(m, np.int64)
    zs = np.empty(m)
    for i in range(N):
        k = 0
        zmin = np.inf
        for j in range(m):
            d0, d1, d2 = P[j, 0] - t[i, 0], P[j, 1] - t[i, 1], P[j, 2] - t[i, 2]
            x = d0 * R[i, 0, 0] + d1 * R[i, 1, 0] + d2 * R[i, 2, 0]
            y = d0 * R[i, 0, 1] + d1 * R[i, 1, 1] + d2 * R[i, 2, 1]
            z = d0 * R[i, 0, 2] + d1 * R[i, 1, 2] + d2 * R[i, 2, 2]
            ix = int(np.floor((x + half) / (2 * half) * n))
            iy = int(np.floor((y + half) / (2 * half) * n))
            if 0 <= ix < n and 0 <= iy < n:
                cells[k] = iy * n + ix
                zs[k] = z
                if z < zmin:
                    zmin = z
                k += 1
        out[i, :, :, 1] = 0.0
        if k == 0:
            continue
        grid[:] = np.inf
        for j in range(k):
            v = zs[j] - zmin
            if v < grid[cells[j]]:
                grid[cells[j]] = v
        for c in range(n * n):
            if grid[c] < np.inf:
                g = grid[c]
                if g > depth_range:
                    g = depth_range
                out[i, c // n, c % n, 0] = g / depth_range
                out[i, c // n, c % n, 1] = 1.0
    return out
