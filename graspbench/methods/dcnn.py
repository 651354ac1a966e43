"""`DcnnMethod`: the trained DCNN (Schmidt et al. 2018) as a `GraspMethod`.

The network maps a depth image straight to the GCP pose in the camera frame, so it needs nothing
from the camera; `camera` is accepted and ignored, except that an image whose size differs from the
model's input raises `InferenceError` (graspbench.model.infer). Post-processing — Z-compensation and
AVPP (paper III-F) — belongs to graspbench.execution and wraps any method; this class returns the raw
network output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspbench.methods.base import GraspMethod


class DcnnMethod(GraspMethod):
    """The DCNN from a model folder.

    checkpoint_dir: a folder with config.json and params.msgpack (or orbax checkpoints); a bare name
    is looked up under `data_dir()/models/` (models trained here), then `assets/models/` (the models
    shipped with the repository, e.g. `table1-cpu`). `predictor`: an already loaded
    `graspbench.model.infer.Predictor` instead (tests, benchmarks).
    """

    def __init__(self, checkpoint_dir: str | Path | None = None, *, name: str | None = None, predictor=None,
                 training_depth: float | None = None):
        from graspbench.model.infer import load_checkpoint

        if predictor is None:
            if checkpoint_dir is None:
                raise ValueError("DcnnMethod needs checkpoint_dir or predictor")
            path = resolve_checkpoint(checkpoint_dir)
            if (path / "config.json").is_file():
                read_training_depth(path)  # before the parameters: a folder without it fails in milliseconds
            predictor = load_checkpoint(path)
        self.predictor = predictor
        self.checkpoint_dir = None if predictor.source is None else Path(predictor.source)
        if training_depth is not None:
            self.training_depth = float(training_depth)
        elif self.checkpoint_dir is not None:
            self.training_depth = read_training_depth(self.checkpoint_dir)
        self.name = name or (f"dcnn:{self.checkpoint_dir.name}" if self.checkpoint_dir else f"dcnn:{predictor.cfg.name}")

    training_depth: float | None = None  # m; from the model folder's training_depth.json

    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        """`depth: (H, W) float32, m` → `(4, 4) float64` T_cam_gcp."""
        depth = np.asarray(depth)
        if depth.ndim != 2:
            raise ValueError(f"{self.name}: predict takes one (H, W) image, got shape {depth.shape}; use predict_batch")
        return self.predictor.predict_poses(depth)[0]

    def predict_batch(self, depths, cameras: Any = None) -> np.ndarray:
        """`depths: (B, H, W) float32, m` → `(B, 4, 4) float64`, one batched forward pass."""
        return self.predictor.predict_poses(depths)

    def predict_labels(self, depths) -> np.ndarray:
        """The raw network output `(B, 6)`: x, y, z m; roll, pitch, yaw rad."""
        return self.predictor.predict_labels(depths)

    def describe(self) -> dict[str, Any]:
        from graspbench.model.dcnn import param_count

        return {**super().describe(), "config": self.predictor.cfg.name, "parameters": param_count(self.predictor.cfg),
                "checkpoint": str(self.checkpoint_dir) if self.checkpoint_dir else None,
                "training_depth_m": self.training_depth}


def resolve_checkpoint(checkpoint_dir: str | Path) -> Path:
    """A model folder: the path as given, or a bare name under `data_dir()/models/` (trained here), then
    `assets/models/` (shipped)."""
    path = Path(checkpoint_dir)
    if not path.exists() and len(path.parts) == 1:
        from graspbench.paths import assets_dir, data_dir

        trained = data_dir() / "models" / path
        path = trained if trained.exists() else assets_dir() / "models" / path
    return path


def read_training_depth(folder: str | Path) -> float:
    """The model folder's training depth (m, `training_depth.json`); TrainingDepthError naming the
    folder and the command that adds it."""
    from graspbench import training_depth

    return float(training_depth.read(folder)["mean_m"])
