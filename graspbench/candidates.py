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

import math

import numpy as np

from graspbench.transforms import approach_alignment, make_pose, rotation_about

TILTS = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0))


def candidates(depth, camera, approach=(0.0, 0.0, 1.0), rolls: int = 12, tilt: float = math.radians(25)) -> np.ndarray:
    """`depth: (H, W) float32, m` → `(len(TILTS) · rolls, 4, 4) float64` candidate T_cam_gcp (see the
    module docstring); `approach` `(3,)`: the hand's approach axis (GCP frame)."""
    from graspbench.methods.baselines import surface_centroid, viewing_ray_frame

    c = surface_centroid(depth, camera)
    base = viewing_ray_frame(c)
    align = approach_alignment(approach)
    a = np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    out = []
    for t in TILTS:
        R_t = np.eye(3) if not any(t) else rotation_about(t, tilt)
        for r in range(rolls):
            R = R_t @ base @ align @ rotation_about(a, 2 * math.pi * r / rolls)
            out.append(make_pose(R, c))
    return np.stack(out)


def height_maps(depth, camera, poses, n: int = 24, half: float = 0.10, depth_range: float = 0.15,
                approach=(0.0, 0.0, 1.0)) -> np.ndarray:
    """What each candidate sees: `poses: (N, 4, 4)` T_cam_gcp → `(N, n, n, 2) float32` (see the module
    docstring). `approach`: the hand's approach axis (GCP frame); the grid spans the two GCP axes
    orthogonal to it."""
    from graspbench.render import backproject

    P = backproject(depth, camera)  # (m, 3) camera frame
    a = np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach)
    A = approach_alignment(a)  # GCP frame with z along the approach
    out = np.ones((len(poses), n, n, 2), np.float32)
    out[..., 1] = 0.0
    for i, T in enumerate(np.asarray(poses, dtype=np.float64)):
        R = T[:3, :3] @ A
        Q = (P - T[:3, 3]) @ R  # (m, 3) in the approach-aligned GCP frame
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
