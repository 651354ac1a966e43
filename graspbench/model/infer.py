"""Inference: a trained DCNN as a function from depth images to GCP poses in the camera frame.

    pred = load_checkpoint("data/models/table1-cpu")     # a model folder (graspbench.model.checkpoint)
    labels = pred.predict_labels(depth)                   # (B, 6) float64: x, y, z m; roll, pitch, yaw rad
    poses = pred.predict_poses(depth)                     # (B, 4, 4) float64 T_cam_gcp

`depth` is `(H, W)`, `(B, H, W)` or `(B, H, W, 1)` float32, m, along the optical axis (0 =
background), H × W the configuration's input size; any other size is a `InferenceError` (the DCNN's
output is in the camera frame, so a resized image of the same field of view would give the same
pose, but resampling depth at object borders invents surfaces: resize on purpose, outside).

Speed (CPU): one image goes through `DCNN(single_image=True)`, whose first dense kernel is stored
transposed — XLA:CPU's matrix-vector product is about twice as fast in that layout (the paper's
kernel is 246 MB); the transposed copy is made on the first single-image call. Batches are padded to
the next power of two (at most `max_batch`, larger inputs are split), so a few compiled shapes serve
any batch size.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from graspbench.errors import GraspbenchError
from graspbench.model import checkpoint as ckpt
from graspbench.model.config import Config
from graspbench.model.dcnn import DCNN, to_single_image_params
from graspbench.model.hypotheses import to_poses
from graspbench.transforms import matrix_to_rpy, pose_from_xyz_rpy


class InferenceError(GraspbenchError, ValueError):
    """An input the model cannot take (wrong image size, NaN depth)."""


def labels_to_poses(labels) -> np.ndarray:
    """`labels: (B, 6)` (x, y, z m; roll, pitch, yaw rad) → `(B, 4, 4) float64` poses, R = Rz·Ry·Rx."""
    labels = np.asarray(labels, dtype=np.float64).reshape(-1, 6)
    return np.stack([pose_from_xyz_rpy(l[:3], l[3:]) for l in labels]) if len(labels) else np.zeros((0, 4, 4))


class Predictor:
    """A DCNN with fixed parameters. `cfg`: its Config; `params`: its parameter pytree."""

    def __init__(self, cfg: Config, params, max_batch: int = 64, source: str | Path | None = None):
        self.cfg = cfg
        self.source = source
        self.max_batch = int(max_batch)
        self.params = jax.device_put(params)
        self._params_single = None
        self._apply = jax.jit(lambda p, x: DCNN(cfg.model).apply({"params": p}, x))
        self._apply_single = jax.jit(lambda p, x: DCNN(cfg.model, single_image=True).apply({"params": p}, x))

    @property
    def input_shape(self) -> tuple[int, int]:
        return self.cfg.model.input_shape

    def _as_batch(self, depth) -> np.ndarray:
        d = np.asarray(depth, dtype=np.float32)
        if d.ndim == 2:
            d = d[None]
        if d.ndim == 4 and d.shape[-1] == 1:
            d = d[..., 0]
        if d.ndim != 3:
            raise InferenceError(f"depth must be (H, W), (B, H, W) or (B, H, W, 1), got shape {np.shape(depth)}")
        if d.shape[1:] != self.input_shape:
            h, w = self.input_shape
            raise InferenceError(f"depth images are {d.shape[1]}×{d.shape[2]} px but the model "
                                 f"({self.cfg.name}) takes {h}×{w}; render at the model's size")
        bad = ~np.isfinite(d).reshape(len(d), -1).all(axis=1)
        if bad.any():
            raise InferenceError(f"depth image {int(np.flatnonzero(bad)[0])} of the batch holds NaN/inf")
        return d[..., None]

    @property
    def multi(self) -> bool:
        """A multi-hypothesis model (`ModelConfig.head = "multi"`, graspbench.model.hypotheses)."""
        return self.cfg.model.head == "multi"

    def predict_labels(self, depth) -> np.ndarray:
        """depth (see the module docstring) → `(B, 6) float64` (x, y, z m; roll, pitch, yaw rad); for a
        multi-hypothesis model, of its most confident hypothesis."""
        if self.multi:
            T = self.predict_poses(depth)
            return np.stack([np.concatenate([t[:3, 3], matrix_to_rpy(t[:3, :3])]) for t in T]) if len(T) else np.zeros((0, 6))
        return self._forward(depth)

    def predict_hypotheses(self, depth) -> tuple[np.ndarray, np.ndarray]:
        """A multi-hypothesis model's `(B, K, 4, 4) float64` poses T_cam_gcp and `(B, K)` confidences."""
        if not self.multi:
            raise InferenceError(f"model {self.cfg.name} has one output pose (head {self.cfg.model.head!r}), no hypotheses")
        return to_poses(self._forward(depth))

    def _forward(self, depth) -> np.ndarray:
        """The network's raw output, float64: `(B, 6)`, or `(B, K, 10)` for the multi head."""
        d = self._as_batch(depth)
        if len(d) == 1:
            if self._params_single is None:
                self._params_single = to_single_image_params(self.params)
            return np.asarray(self._apply_single(self._params_single, d), dtype=np.float64)
        out = []
        for b in range(0, len(d), self.max_batch):
            chunk = d[b:b + self.max_batch]
            n = len(chunk)
            size = min(self.max_batch, 1 << (n - 1).bit_length())
            if size > n:
                chunk = np.concatenate([chunk, np.zeros((size - n,) + chunk.shape[1:], np.float32)])
            out.append(np.asarray(self._apply(self.params, chunk), dtype=np.float64)[:n])
        return np.concatenate(out) if out else np.zeros((0,) + self.cfg.model.output_shape)

    def predict_poses(self, depth) -> np.ndarray:
        """depth → `(B, 4, 4) float64` T_cam_gcp, the GCP pose in the camera frame (a multi-hypothesis
        model's most confident hypothesis)."""
        if self.multi:
            T, conf = self.predict_hypotheses(depth)
            return T[np.arange(len(T)), np.argmax(conf, axis=1)] if len(T) else np.zeros((0, 4, 4))
        return labels_to_poses(self._forward(depth))

    def warmup(self, batch_sizes=(1,)) -> None:
        """Compile for these batch sizes now (first calls otherwise include compilation)."""
        h, w = self.input_shape
        for b in batch_sizes:
            self._forward(np.full((b, h, w), self.cfg.model.input_offset, np.float32))


def load_checkpoint(folder: str | Path, max_batch: int = 64) -> Predictor:
    """A `Predictor` from a model folder (config.json + params.msgpack, or the latest orbax checkpoint)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ckpt.CheckpointError(f"{folder}: no such model folder")
    cfg = ckpt.read_config(folder)
    return Predictor(cfg, ckpt.load_params(folder, cfg), max_batch=max_batch, source=folder)


def random_predictor(cfg: Config, seed: int | None = None) -> Predictor:
    """An untrained model (parameters from `seed`, default `cfg.train.seed`): for benchmarks and tests."""
    from graspbench.model.dcnn import init_params

    return Predictor(cfg, init_params(cfg, jax.random.key(cfg.train.seed if seed is None else seed)))


__all__ = ["InferenceError", "Predictor", "labels_to_poses", "load_checkpoint", "random_predictor"]
