"""Locations, seeds and the error of the dataset stages (`graspbench.dataset`)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from graspbench import paths
from graspbench.errors import GraspbenchError


class DatasetError(GraspbenchError):
    """A dataset cannot be built, read or trusted (missing grasp database, corrupt shard, ...)."""


# ---------------------------------------------------------------------- locations and seeds
def dataset_dir(task) -> Path:
    """`data_dir()/datasets/<task name>-<task.stage_hash("dataset")[:12]>/`."""
    return paths.data_dir() / "datasets" / f"{task.name}-{task.stage_hash('dataset')[:12]}"


def object_key(name: str) -> int:
    """A stable 32-bit key of an object name (first 8 hex digits of its SHA-256)."""
    return int(hashlib.sha256(name.encode()).hexdigest()[:8], 16)


def sample_rng(seed: int, name: str, k: int) -> np.random.Generator:
    """The random stream of sample `k` of object `name`: `SeedSequence(seed, spawn_key=(object_key(name), k))`."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(object_key(name), int(k))))

