"""Baseline methods for the leaderboard: what a learned method has to beat, and an upper bound.

* `CentroidMethod` — approach the centroid of the object's visible surface along the viewing ray,
  with the hand's own approach axis (`hand.toml` `approach_axis`, GCP frame: +z for ARMAR-III and the
  grippers, −z for LEAP, −y for the Shadow Hand) put on the ray; fixed roll (for a +z approach the GCP
  y is as close to the image's "down" as the approach allows, like Φ).
* `RandomMethod` — a uniformly random orientation at that same centroid.
* `OracleMethod` — the planner's grasp that the dataset generator would have selected for this very
  view (the lowest penalty relative to Φ, paper III-C), using the object's true pose and grasp
  database: what the DCNN is trained to output, so an upper bound of the pipeline.

All read the camera (`graspbench.render.PinholeCamera`: `focal`, `cx`, `cy`, `width`, `height`) and
work on the real geometry, so they skip Z-compensation; AVPP applies to them as to any method.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np

from graspbench.methods.base import GraspMethod, GroundTruthMethod
from graspbench.transforms import approach_alignment, make_pose  # noqa: F401 - approach_alignment re-exported


def surface_centroid(depth, camera) -> np.ndarray:
    """Mean camera-frame point `(3,)` (m) of the object pixels of `depth`."""
    from graspbench.execution import check_depth
    from graspbench.render import backproject

    return backproject(check_depth(depth), camera).mean(axis=0)


def viewing_ray_frame(p, up_hint=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rotation `(3, 3)` whose z points from the camera through `p` and whose y is the closest
    direction to `up_hint` (camera y = image down) orthogonal to it."""
    z = np.asarray(p, dtype=np.float64) / np.linalg.norm(p)
    y = np.asarray(up_hint, dtype=np.float64) - z * (z @ up_hint)
    if np.linalg.norm(y) < 1e-6:
        y = np.array([1.0, 0.0, 0.0]) - z * z[0]
    y /= np.linalg.norm(y)
    return np.stack([np.cross(y, z), y, z], axis=1)


class CentroidMethod(GraspMethod):
    """GCP at the visible surface centroid, the hand's approach axis `approach` `(3,)` (GCP frame,
    the hand's `approach_axis`) along the viewing ray, fixed roll."""

    name = "centroid"
    z_compensation = False
    approach: tuple[float, float, float] = (0.0, 0.0, 1.0)  # the default for subclasses with their own __init__

    def __init__(self, approach=(0.0, 0.0, 1.0)):
        self.approach = tuple(float(x) for x in np.asarray(approach, dtype=np.float64) / np.linalg.norm(approach))

    @classmethod
    def for_task(cls, task) -> CentroidMethod:
        from graspbench.hands import load_hand

        return cls(load_hand(task.config["hand"]).approach_axis)

    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        p = surface_centroid(depth, camera)
        return make_pose(viewing_ray_frame(p) @ approach_alignment(self.approach), p)

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "approach": list(self.approach)}


class RandomMethod(GraspMethod):
    """GCP at the visible surface centroid, orientation uniform on SO(3). The draw is seeded by
    `seed` and the image's bytes, so the same image always gets the same grasp (resumable runs)."""

    name = "random"
    z_compensation = False

    def __init__(self, seed: int = 0):
        self.seed = int(seed)

    def predict(self, depth: np.ndarray, camera: Any = None) -> np.ndarray:
        from graspbench.dataset import random_rotation

        d = np.ascontiguousarray(depth, dtype=np.float32)
        key = int.from_bytes(hashlib.sha256(d.tobytes()).digest()[:8], "little")
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(key,)))
        return make_pose(random_rotation(rng), surface_centroid(d, camera))

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "seed": self.seed}


class OracleMethod(GroundTruthMethod):
    """The grasp-database grasp the dataset would label this view with (`graspbench.dataset.select_grasp`).

    hand: hand name (whose grasp databases to read); phi `(4, 4)`, theta m, omega rad: the task's
    selection settings. Databases are read once per object."""

    name = "oracle"

    def __init__(self, hand: str, phi, theta: float, omega: float):
        self.hand, self.phi, self.theta, self.omega = hand, np.asarray(phi, dtype=np.float64), float(theta), float(omega)
        self._poses: dict[str, np.ndarray] = {}

    @classmethod
    def for_task(cls, task) -> OracleMethod:
        from graspbench.dataset import SampleConfig

        from graspbench.hands import load_hand

        # Φ for this hand: its approach axis where Φ's z (ARMAR-III's approach) points
        cfg = SampleConfig.from_section(task.config["dataset"], load_hand(task.config["hand"]).approach_axis)
        return cls(task.config["hand"], cfg.phi, cfg.theta, cfg.omega)

    def poses(self, object_name: str) -> np.ndarray:
        if object_name not in self._poses:
            from graspbench.grasp_db import GraspDatabaseError, db_path, read_db

            path = db_path(self.hand, object_name)
            if not path.is_file():
                raise GraspDatabaseError(f"{path}: no grasp database for {object_name!r}; the oracle needs one "
                                         f"(python -m graspbench plan --objects {object_name})")
            db = read_db(path)
            if len(db) == 0:
                raise GraspDatabaseError(f"{path}: the grasp database of {object_name!r} is empty")
            from graspbench.hands.registry import hand_hash_of

            current = hand_hash_of(self.hand)
            if db.meta.get("hand_hash") not in (None, current):  # None: a database made by hand, no hash
                raise GraspDatabaseError(f"{path}: planned with another model of hand {self.hand!r} (hand hash "
                                         f"{db.meta.get('hand_hash')} there, {current} now); plan it again: "
                                         f"python -m graspbench plan --hand {self.hand} --objects {object_name}")
            self._poses[object_name] = db.poses
        return self._poses[object_name]

    def predict_with_truth(self, depth, camera, object_name: str, T_cam_obj) -> np.ndarray:
        from graspbench.dataset import select_grasp

        T = np.matmul(np.asarray(T_cam_obj, dtype=np.float64), self.poses(object_name))
        i, _ = select_grasp(T, self.phi, self.theta, self.omega)
        return T[i]

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "hand": self.hand, "theta": self.theta, "omega": self.omega,
                "phi": np.round(self.phi, 12).tolist()}

    def input_digests(self, objects) -> dict[str, str | None]:
        """`{object: digest (16 hex)}` of what the oracle reads per object, part of its fingerprint: the
        SHA-256 of its grasp database's `poses` array (`graspbench.io.arrays_digest`), so a re-planned
        database with other grasps invalidates its results and one with the same grasps (a `plan --force`,
        another backend; only the timing differs) keeps them. None where there is no database; an
        unreadable file stands for itself (`file:` + the SHA-256 of its bytes)."""
        import hashlib

        from graspbench.grasp_db import GraspDatabaseError, db_path, read_db
        from graspbench.io import arrays_digest

        out: dict[str, str | None] = {}
        for o in objects:
            path = db_path(self.hand, o)
            if not path.is_file():
                out[o] = None
                continue
            try:
                out[o] = arrays_digest({"poses": np.ascontiguousarray(read_db(path).poses, dtype=np.float64)})[:16]
            except GraspDatabaseError:
                out[o] = "file:" + hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        return out
