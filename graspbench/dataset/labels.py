"""Grasp selection and labels (Schmidt et al. 2018, §III-C steps 4-5): the penalty of each grasp
relative to Φ, Θ_best, and the 6-D label of a GCP pose. Pure NumPy; camera frame throughout."""

from __future__ import annotations

import numpy as np

from graspbench.transforms import matrix_to_rpy


# ---------------------------------------------------------------------- grasp selection
def rotation_angles(R, R_ref) -> np.ndarray:
    """`R: (N, 3, 3)`, `R_ref: (3, 3)` → `(N,) float64` angle (rad, in [0, π]) of each R_refᵀ·R_i
    (the axis-angle difference), computed stably with atan2(‖sin‖, cos)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    D = np.einsum("ji,njk->nik", np.asarray(R_ref, dtype=np.float64), R)  # R_refᵀ R_i
    cos = 0.5 * (np.trace(D, axis1=1, axis2=2) - 1.0)
    sin = 0.5 * np.linalg.norm(np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], 1), axis=1)
    return np.arctan2(sin, cos)


def grasp_penalties(T_cam_gcp, phi, theta: float, omega: float) -> np.ndarray:
    """The paper's penalty of each grasp: ‖p_i − p_Φ‖/θ + axisAngle(R_i, R_Φ)/ω.

    `T_cam_gcp: (N, 4, 4) float64` grasps, camera frame; `phi: (4, 4) float64` Φ, camera frame;
    θ in m, ω in rad. Returns `(N,) float64` (dimensionless)."""
    T = np.asarray(T_cam_gcp, dtype=np.float64).reshape(-1, 4, 4)
    phi = np.asarray(phi, dtype=np.float64)
    dp = np.linalg.norm(T[:, :3, 3] - phi[:3, 3], axis=1)
    return dp / theta + rotation_angles(T[:, :3, :3], phi[:3, :3]) / omega


def select_grasp(T_cam_gcp, phi, theta: float, omega: float) -> tuple[int, float]:
    """Θ_best: (index of the lowest penalty — the first on ties, its penalty)."""
    p = grasp_penalties(T_cam_gcp, phi, theta, omega)
    i = int(np.argmin(p))
    return i, float(p[i])


def label_of(T) -> np.ndarray:
    """`(4, 4)` GCP pose (camera frame) → `(6,) float64` label (x, y, z) m, (roll, pitch, yaw) rad."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[:3, 3], matrix_to_rpy(T[:3, :3])])


