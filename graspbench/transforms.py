"""Pose conventions in one place: 4×4 homogeneous matrices, roll-pitch-yaw, MuJoCo quaternions.

Inside graspbench a pose is a `(4, 4) float64` homogeneous matrix in metres. Roll-pitch-yaw follows
Simox and the paper: R = Rz(yaw) · Ry(pitch) · Rx(roll). MuJoCo stores quaternions as (w, x, y, z);
scipy as (x, y, z, w). Every conversion goes through this module.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rpy_to_matrix(rpy) -> np.ndarray:
    """`rpy: (3,) float64, rad` (roll, pitch, yaw) → `(3, 3)` rotation Rz(yaw)·Ry(pitch)·Rx(roll)."""
    roll, pitch, yaw = np.asarray(rpy, dtype=np.float64)
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


def matrix_to_rpy(R) -> np.ndarray:
    """`(3, 3)` rotation → `(3,)` (roll, pitch, yaw) in rad, the inverse of `rpy_to_matrix`."""
    yaw, pitch, roll = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_euler("ZYX")
    return np.array([roll, pitch, yaw])


def make_pose(R=None, t=None) -> np.ndarray:
    """Homogeneous `(4, 4)` matrix from a rotation `(3, 3)` and a translation `(3,)` in m."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = t
    return T


def pose_from_xyz_rpy(xyz, rpy) -> np.ndarray:
    return make_pose(rpy_to_matrix(rpy), xyz)


def invert(T) -> np.ndarray:
    """Inverse of a rigid transform `(4, 4)`."""
    T = np.asarray(T, dtype=np.float64)
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


def quat_wxyz_from_matrix(R) -> np.ndarray:
    """`(3, 3)` rotation → MuJoCo quaternion `(4,)` (w, x, y, z), w ≥ 0 (MuJoCo's `mju_mat2Quat`:
    ~1 µs, against ~100 µs through scipy; this sits in the planner's retreat loop)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q if q[0] >= 0 else -q


def matrix_from_quat_wxyz(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64)
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def rotation_about(axis, angle) -> np.ndarray:
    """`(3, 3)` rotation by `angle` rad about the unit `axis`."""
    axis = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def look_at_z(z_axis, up_hint=(0.0, 0.0, 1.0)) -> np.ndarray:
    """A rotation whose z column is `z_axis` (normalised); x is chosen orthogonal to `up_hint`."""
    z = np.asarray(z_axis, dtype=np.float64)
    z = z / np.linalg.norm(z)
    up = np.asarray(up_hint, dtype=np.float64)
    if abs(np.dot(up, z)) > 0.99:
        up = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def approach_alignment(approach) -> np.ndarray:
    """Rotation `(3, 3)` Q with `Q @ a = e_z` for the unit approach axis `a` (GCP frame): the smallest
    such rotation, or for `a = −e_z` a half turn about x. `R = viewing_ray_frame(p) @ Q` then puts the
    hand's approach axis on the viewing ray (`R @ a` = the ray)."""
    a = np.asarray(approach, dtype=np.float64)
    a = a / np.linalg.norm(a)
    z = np.array([0.0, 0.0, 1.0])
    c = float(a @ z)
    if c > 1.0 - 1e-12:
        return np.eye(3)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(a, z)
    k /= np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    angle = np.arccos(np.clip(c, -1.0, 1.0))
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)
