"""One training sample (steps 1-3 of `graspbench.dataset`): the task's `[dataset]` section as a
`SampleConfig`, and `ObjectSampler`, which draws sample k of an object from its own random stream
(`sample_rng`) with `graspbench.views.draw_view` and labels it (`graspbench.dataset.labels`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from graspbench.dataset.base import DatasetError, sample_rng
from graspbench.dataset.labels import label_of, select_grasp
from graspbench.transforms import approach_alignment, make_pose, rpy_to_matrix
from graspbench.views import ObjectGeometry, draw_view


# ---------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class SampleConfig:
    """The `[dataset]` section of a task (see graspbench.tasks). Lengths m, angles rad.

    phi: `(4, 4) float64` Φ, GCP pose in the camera frame, for the hand's approach axis (the task's
    `[dataset.phi]` is written for a GCP whose +z is the approach, as ARMAR-III's; `from_section` with
    another hand's `approach_axis` turns it so that that axis points where Φ's z does).
    noise: `graspbench.render.DepthNoise`."""

    seed: int = 0
    samples_per_object: int = 5000
    shard_size: int = 500
    distance: float = 0.42
    distance_spread: float = 0.05
    lateral: str = "in_view"
    lateral_max: float = 0.1
    margin_px: int = 2
    min_pixels: int = 20
    max_redraws: int = 200
    theta: float = 0.04
    omega: float = math.pi / 16
    phi: np.ndarray = field(default_factory=lambda: phi_pose())
    noise: Any = None

    @classmethod
    def from_section(cls, ds: dict[str, Any], approach_axis=(0.0, 0.0, 1.0)) -> SampleConfig:
        """The section as a config; `approach_axis` `(3,)`: the hand's (GCP frame), which Φ's z stands for."""
        from graspbench.render import DepthNoise

        d = {k: v for k, v in ds.items() if k not in ("phi", "noise")}
        phi = phi_pose(ds["phi"]["xyz"], ds["phi"]["rpy"])
        phi[:3, :3] = phi[:3, :3] @ approach_alignment(approach_axis)
        return cls(**d, phi=phi, noise=DepthNoise(**ds["noise"]))


def phi_pose(xyz=None, rpy=None) -> np.ndarray:
    """Φ as `(4, 4) float64` (camera frame) from xyz (m) and rpy (rad); defaults: `graspbench.tasks.DEFAULT_PHI_*`."""
    from graspbench.tasks import DEFAULT_PHI_RPY, DEFAULT_PHI_XYZ

    return make_pose(rpy_to_matrix(DEFAULT_PHI_RPY if rpy is None else rpy), DEFAULT_PHI_XYZ if xyz is None else xyz)


@dataclass
class Sample:
    """One training sample. depth: `(H, W) float32, m` (before storage rounding); poses `(4, 4) float64`,
    camera frame; label `(6,) float64`; redraws: rejected draws per REDRAW_REASONS."""

    object: str
    sample_index: int
    depth: np.ndarray
    object_pose: np.ndarray
    label_pose: np.ndarray
    label: np.ndarray
    grasp_index: int
    penalty: float
    distance: float
    object_pixels: int
    redraws: dict[str, int]


class ObjectSampler:
    """Makes the samples of one object: its geometry, its grasps (`grasps: (N, 4, 4) float64`, GCP poses
    in the object frame), a camera and a `DepthRenderer` (built here unless given; one per process)."""

    def __init__(self, geom: ObjectGeometry, grasps, camera, cfg: SampleConfig, renderer=None):
        from graspbench.render import DepthRenderer

        self.geom, self.camera, self.cfg = geom, camera, cfg
        self.grasps = np.ascontiguousarray(np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4))
        if len(self.grasps) == 0:
            raise DatasetError(f"{geom.name}: the grasp database has no grasps")
        self.renderer = renderer or DepthRenderer.for_mesh(geom.vertices, geom.faces, camera, name=geom.name)

    def close(self) -> None:
        self.renderer.close()

    def sample(self, k: int) -> Sample:
        """Sample `k` (deterministic in (cfg.seed, object, k)): its view (`graspbench.views.draw_view`,
        the same function evaluation draws with), then the label. Raises DatasetError after
        `max_redraws` rejected draws, RenderError on NaN depth."""
        cfg = self.cfg
        rng = sample_rng(cfg.seed, self.geom.name, k)
        view, redraws = draw_view(rng, self.geom, self.camera, cfg, self.renderer)
        if view is None:
            raise DatasetError(
                f"{self.geom.name}: sample {k}: no valid view in {cfg.max_redraws} draws ({redraws}); "
                f"the object (radius {self.geom.radius * 1000:.0f} mm about its centre) may be too large for the "
                f"camera's {math.degrees(self.camera.fovy):.0f}° field of view at {cfg.distance:.2f} m, or lateral/min_pixels "
                "settings reject every view")
        T = view.T_cam_obj
        T_cam_gcp = np.matmul(T, self.grasps)
        i, pen = select_grasp(T_cam_gcp, cfg.phi, cfg.theta, cfg.omega)
        return Sample(self.geom.name, int(k), view.depth, T, T_cam_gcp[i], label_of(T_cam_gcp[i]), i, pen, view.z,
                      view.object_pixels, view.redraws)


