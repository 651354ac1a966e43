"""Labels for the multi-hypothesis head: each view's M database grasps nearest Φ, from the dataset
alone (its shards' object poses and the grasp databases its manifest names).

For a view with object pose T_cam_obj and the object's database grasps T_obj_gcp (G of them, as the
dataset used), the grasps in the camera frame are ranked by the paper's selection penalty
(‖p − p_Φ‖/θ + angle(R, R_Φ)/ω, `graspbench.dataset.grasp_penalties`, the dataset's own θ, ω and Φ)
and the first M are the targets, the paper's label (Θ_best) first. Nothing here uses the evaluation
objects: the targets come from the training objects' databases, which the dataset was built from.

    src = TargetSource(Dataset(path), targets=8, indices=train_rows)   # a BatchSource for train.py
    train, val = TargetSource.split_by_objects(ds, 8, ["golf_ball", ...])

Labels: `(n, M · 12) float32` (graspbench.model.hypotheses.pack_targets: x, y, z m, then R row-major,
camera frame, per target).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from graspbench.model.hypotheses import pack_targets
from graspbench.model.sources import DatasetSource, TrainingError


def nearest_grasps(T_cam_obj, grasps, phi, theta: float, omega: float, m: int) -> np.ndarray:
    """`T_cam_obj: (n, 4, 4)` object poses (camera frame), `grasps: (G, 4, 4)` GCP poses (object frame),
    `phi: (4, 4)` Φ (camera frame), θ m, ω rad → `(n, m, 4, 4) float64` the m grasps (camera frame) of
    lowest penalty per view, ascending (ties: lower database row first, as `select_grasp`); m > G
    repeats the last."""
    from graspbench.dataset import grasp_penalties

    T = np.asarray(T_cam_obj, dtype=np.float64).reshape(-1, 4, 4)
    G = np.asarray(grasps, dtype=np.float64).reshape(-1, 4, 4)
    out = np.empty((len(T), m, 4, 4))
    for i, Tv in enumerate(T):
        cam = np.matmul(Tv, G)
        order = np.argsort(grasp_penalties(cam, phi, theta, omega), kind="stable")[:m]
        if len(order) < m:
            order = np.concatenate([order, np.repeat(order[-1:], m - len(order))])
        out[i] = cam[order]
    return out


class TargetSource(DatasetSource):
    """A dataset as a `BatchSource` whose labels are each view's `targets` nearest grasps
    (`(B, targets · 12)`), for `ModelConfig.head = "multi"`."""

    def __init__(self, dataset, targets: int, indices=None, pool_shards: int = 4, shuffle: bool = True,
                 drop_last: bool = True, name: str | None = None):
        super().__init__(dataset, indices, pool_shards, shuffle, drop_last, name)
        from graspbench.dataset import SampleConfig

        m = self.dataset.manifest
        self.targets = int(targets)
        self.sample_cfg = SampleConfig.from_section(m["config"]["dataset"], m["hand"].get("approach_axis", (0.0, 0.0, 1.0)))
        self._grasps: dict[str, np.ndarray] = {}

    def grasps_of(self, obj: str) -> np.ndarray:
        """`(G, 4, 4)` the object's database grasps the dataset used (its manifest's file, checked by
        its payload hash)."""
        if obj not in self._grasps:
            from graspbench import paths
            from graspbench.grasp_db import read_db

            entry = self.dataset.manifest["objects"][obj]["grasp_db"]
            path = Path(entry["path"])
            if not path.is_absolute():
                path = paths.data_dir() / path
            if not path.is_file():
                raise TrainingError(f"{self.dataset.path}/manifest.json: objects.{obj}.grasp_db: {path} is missing; "
                                    f"the multi head's labels need the grasp databases the dataset was built from "
                                    f"(python -m graspbench plan --objects {obj})")
            db = read_db(path)
            # the manifest names the database by its content hash (older manifests: the file's payload checksum)
            have, want = ((db.content_sha256, entry["content_sha256"]) if "content_sha256" in entry
                          else (db.payload_sha256, entry.get("sha256")))
            if want and have != want:
                raise TrainingError(f"{path}: its grasps differ from those dataset {self.dataset.path.name} was built "
                                    f"from (content {have[:12]} ≠ {str(want)[:12]}); rebuild the dataset")
            self._grasps[obj] = np.asarray(db.poses[: int(entry["grasps"])], dtype=np.float64)
        return self._grasps[obj]

    def shard_arrays(self, i: int) -> dict[str, np.ndarray]:
        A = self.dataset.load_shard(i, keys=("depth", "object_pose"))
        obj = self.dataset.shards[i]["object"]
        c = self.sample_cfg
        poses = nearest_grasps(A["object_pose"], self.grasps_of(obj), c.phi, c.theta, c.omega, self.targets)
        return {"depth": A["depth"], "label": pack_targets(poses)}

    @classmethod
    def split_by_objects(cls, dataset, targets: int, val_objects, pool_shards: int = 4) -> tuple[TargetSource, TargetSource | None]:
        """(train, validation on unseen objects): every sample of `val_objects` in validation."""
        from graspbench.dataset import Dataset

        ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        tr, va = object_split(ds, val_objects)
        val = cls(ds, targets, va, pool_shards, shuffle=False, drop_last=False, name=f"{ds.path.name}/unseen") if len(va) else None
        return cls(ds, targets, tr, pool_shards, name=f"{ds.path.name}/train"), val

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "labels": f"{self.targets} database grasps nearest phi per view (multi head)"}


def object_split(dataset, val_objects) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices (manifest order) of the training objects and of `val_objects` (held out whole).
    An object the dataset lacks is a TrainingError naming it and the dataset's objects."""
    val_objects = list(val_objects)
    objs = list(dataset.objects)
    missing = [o for o in val_objects if o not in objs]
    if missing:
        raise TrainingError(f"train.val_objects: {missing} not in dataset {dataset.path.name} (its objects: {', '.join(objs)})")
    is_val = np.concatenate([np.full(int(s["samples"]), s["object"] in val_objects) for s in dataset.shards])
    idx = np.arange(len(is_val))
    return idx[~is_val], idx[is_val]


def object_split_source(ds, cfg) -> tuple[DatasetSource, DatasetSource | None]:
    """The training and validation sources of `cfg` on dataset `ds`: the multi head's `TargetSource`
    or the stored-label `DatasetSource`; validation on unseen objects (`train.val_objects`) when set,
    else a seeded `train.val_fraction` split of the samples."""
    t = cfg.train
    if cfg.model.head == "multi":
        if t.val_objects:
            tr, va = object_split(ds, t.val_objects)
            va = _spread(va, t.val_max_batches * t.batch_size)
            val = TargetSource(ds, cfg.loss.targets, va, t.pool_shards, shuffle=False, drop_last=False,
                               name=f"{ds.path.name}/unseen") if len(va) else None
            return TargetSource(ds, cfg.loss.targets, tr, t.pool_shards, name=f"{ds.path.name}/train"), val
        from graspbench.model.sources import split_indices

        tr, va = split_indices(len(ds), t.val_fraction, t.seed)
        val = TargetSource(ds, cfg.loss.targets, va, t.pool_shards, shuffle=False, drop_last=False,
                           name=f"{ds.path.name}/val") if len(va) else None
        return TargetSource(ds, cfg.loss.targets, tr, t.pool_shards, name=f"{ds.path.name}/train"), val
    if t.val_objects:
        tr, va = object_split(ds, t.val_objects)
        va = _spread(va, t.val_max_batches * t.batch_size)
        val = DatasetSource(ds, va, t.pool_shards, shuffle=False, drop_last=False, name=f"{ds.path.name}/unseen") if len(va) else None
        return DatasetSource(ds, tr, t.pool_shards, name=f"{ds.path.name}/train"), val
    return DatasetSource.split(ds, t.val_fraction, t.seed, t.pool_shards)


def _spread(indices: np.ndarray, n: int) -> np.ndarray:
    """At most `n` of `indices` (0 = all), evenly spaced, so that a capped validation
    (`train.val_max_batches`) sees every held-out object, not the first one's samples alone."""
    if n <= 0 or len(indices) <= n:
        return indices
    return indices[np.linspace(0, len(indices) - 1, n).round().astype(np.int64)]
