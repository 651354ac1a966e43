"""The `GraspMethod` interface: one depth image (and its camera) in, one grasp pose out.

Every grasp-synthesis method the benchmark compares — the DCNN, baselines, the planner oracle —
implements it, so the evaluation code never needs to know which one it runs:

    method = DcnnMethod("data/models/table1-cpu")
    T_cam_gcp = method.predict(depth, camera)        # (4, 4) float64

Conventions (DESIGN.md): `depth` is `(H, W) float32, m, along the optical axis` (0 = background); the
returned pose is the GCP of the hand in the camera frame (x right, y down, z forward, m), a rigid
transform. `camera` is whatever camera object the caller has (e.g. `graspbench.render.PinholeCamera`);
a method reads only the attributes it needs and documents them — the DCNN needs none.
"""

from __future__ import annotations

import abc
from typing import Any, Sequence

import numpy as np


class GraspMethod(abc.ABC):
    """Base class of grasp-synthesis methods. Subclasses set `name` and implement `predict`;
    `predict_batch` defaults to a loop over `predict` (override it when batching is faster)."""

    name: str = "method"
    #: Run this method on Z-compensated images (paper III-F). True for methods trained at one distance
    #: (the DCNN); geometric methods that read the camera can turn it off.
    z_compensation: bool = True
    #: The depth (m) Z-compensation shifts this method's images to: the mean object-pixel depth of its
    #: training images (a DCNN's model folder carries it, `graspbench.training_depth`). None: the task's
    #: `[execution] distance` (default `[dataset] distance`).
    training_depth: float | None = None

    @abc.abstractmethod
    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        """`depth: (H, W) float32, m` → `(4, 4) float64` GCP pose in the camera frame."""

    def predict_batch(self, depths, cameras: Any | Sequence[Any] = None) -> np.ndarray:
        """`depths: (B, H, W) float32, m` → `(B, 4, 4) float64`. `cameras`: one camera for all images
        or a sequence of B."""
        depths = np.asarray(depths)
        cams = cameras if isinstance(cameras, (list, tuple)) else [cameras] * len(depths)
        if len(cams) != len(depths):
            raise ValueError(f"{self.name}: {len(depths)} images but {len(cams)} cameras")
        out = [self.predict(d, c) for d, c in zip(depths, cams)]
        return np.stack(out) if out else np.zeros((0, 4, 4))

    def describe(self) -> dict[str, Any]:
        """JSON-able description for result provenance."""
        return {"name": self.name, "class": type(self).__name__}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class GroundTruthMethod(GraspMethod):
    """A method that also sees the sample's ground truth (object name and true pose): oracles and
    upper bounds only, never a method that claims to grasp *unknown* objects. The evaluation calls
    `predict_with_truth`; `predict` alone raises."""

    z_compensation = False

    @abc.abstractmethod
    def predict_with_truth(self, depth: np.ndarray, camera: Any, object_name: str, T_cam_obj: np.ndarray) -> np.ndarray:
        """Like `predict`, given also the object's name and its true pose `(4, 4)` in the camera frame."""

    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        raise TypeError(f"{self.name} needs the ground truth: call predict_with_truth")


def is_rigid_transform(T, tol: float = 1e-6) -> bool:
    """True if `T` is a `(4, 4)` finite homogeneous rigid transform (R orthonormal, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    R = T[:3, :3]
    return (np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol
            and np.allclose(T[3], [0, 0, 0, 1], atol=tol))
