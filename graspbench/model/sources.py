"""Training data sources (`BatchSource`): the sharded dataset, in-memory arrays, and the checked,
prefetched batch stream the training loop reads (see `graspbench.model.train` for the contract).

A batch is `(depth, label[, meta])` or has `.depth`/`.label`: depth `(B, H, W, 1) float32` m along
the optical axis (0 = background), label `(B, 6) float32` (x, y, z m; roll, pitch, yaw rad) of the GCP
in the camera frame. `_stream` checks every batch for NaN/±inf (`BadBatchError`) before training.
"""

from __future__ import annotations

import inspect
import itertools
import math
import queue
import threading
from dataclasses import dataclass
from typing import Any, Iterator, Protocol

import numpy as np

from graspbench.errors import GraspbenchError


class TrainingError(GraspbenchError, RuntimeError):
    """Training cannot start or continue (bad data source, mismatched resume, ...)."""


class BadBatchError(TrainingError, ValueError):
    """A batch holds NaN or ±inf; it was not trained on."""


class BatchSource(Protocol):
    num_samples: int

    def epoch(self, seed: int, epoch_index: int, batch_size: int) -> Iterator[Any]: ...


def split_indices(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded split of range(n): (train, val) sorted index arrays, round(n·val_fraction) in val
    (at least 1 when val_fraction > 0 and n > 1)."""
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n > 1:
        n_val = min(max(n_val, 1), n - 1)
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0x7A1,)))
    perm = rng.permutation(n)
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def _epoch_rng(seed: int, epoch_index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0xE90C, int(epoch_index))))


class ArraySource:
    """In-memory arrays as a `BatchSource`. depth `(N, H, W[, 1]) float32 m`, label `(N, 6)` (or
    `(N, 12·M)`, the multi head's targets);
    `indices` selects the samples of this source (e.g. one side of `split_indices`)."""

    def __init__(self, depth, label, indices=None, shuffle: bool = True, drop_last: bool = True, name: str = "arrays"):
        depth = np.asarray(depth, dtype=np.float32)
        self.depth = depth if depth.ndim == 4 else depth[..., None]
        self.label = np.asarray(label, dtype=np.float32)
        if len(self.depth) != len(self.label) or self.label.ndim != 2:
            raise TrainingError(f"{name}: need depth (N, H, W[, 1]) and label (N, L) (L = 6, or 12 per target for the "
                                f"multi head), got {depth.shape} and {self.label.shape}")
        self.indices = np.arange(len(self.depth)) if indices is None else np.asarray(indices, dtype=np.int64)
        self.shuffle, self.drop_last, self.name = shuffle, drop_last, name

    @property
    def num_samples(self) -> int:
        return len(self.indices)

    @classmethod
    def split(cls, depth, label, val_fraction: float, seed: int, name: str = "arrays") -> tuple[ArraySource, ArraySource | None]:
        tr, va = split_indices(len(depth), val_fraction, seed)
        val = cls(depth, label, va, shuffle=False, drop_last=False, name=f"{name}/val") if len(va) else None
        return cls(depth, label, tr, name=f"{name}/train"), val

    def epoch(self, seed: int, epoch_index: int, batch_size: int, start: int = 0) -> Iterator[tuple]:
        idx = self.indices[_epoch_rng(seed, epoch_index).permutation(len(self.indices))] if self.shuffle else self.indices
        end = len(idx) // batch_size * batch_size if self.drop_last else len(idx)
        for b in range(start * batch_size, end, batch_size):
            rows = idx[b:b + batch_size]
            yield self.depth[rows], self.label[rows], {"index": rows}

    def describe(self) -> dict[str, Any]:
        return {"kind": "arrays", "name": self.name, "samples": self.num_samples, "image": list(self.depth.shape[1:3])}


class DatasetSource:
    """A built `graspbench.dataset.Dataset` (or a subset of its samples, `indices` in manifest order)
    as a `BatchSource`, streamed shard by shard.

    Epoch (seed, e): the shards holding selected samples are permuted, taken `pool_shards` at a
    time, and the selected samples of those shards (plus the remainder of the previous group) are
    permuted and cut into batches — the same scheme as `Dataset.batches`, but planned from the
    manifest's counts alone, so skipping batches on resume reads nothing, and restricted to
    `indices` so that a validation split can be held out. Memory: about pool_shards + 1 shards.
    """

    def __init__(self, dataset, indices=None, pool_shards: int = 4, shuffle: bool = True, drop_last: bool = True,
                 name: str | None = None):
        from graspbench.dataset import Dataset

        self.dataset = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        n = len(self.dataset)
        self.indices = np.arange(n) if indices is None else np.sort(np.asarray(indices, dtype=np.int64))
        self.pool_shards, self.shuffle, self.drop_last = max(1, int(pool_shards)), shuffle, drop_last
        self.name = name or self.dataset.path.name
        self._offsets = np.cumsum([0] + [int(s["samples"]) for s in self.dataset.shards])
        shard_of = np.searchsorted(self._offsets, self.indices, side="right") - 1
        self._by_shard = {int(s): self.indices[shard_of == s] for s in np.unique(shard_of)}

    @classmethod
    def split(cls, dataset, val_fraction: float, seed: int, pool_shards: int = 4) -> tuple[DatasetSource, DatasetSource | None]:
        from graspbench.dataset import Dataset

        ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
        tr, va = split_indices(len(ds), val_fraction, seed)
        val = cls(ds, va, pool_shards, shuffle=False, drop_last=False, name=f"{ds.path.name}/val") if len(va) else None
        return cls(ds, tr, pool_shards, name=f"{ds.path.name}/train"), val

    @property
    def num_samples(self) -> int:
        return len(self.indices)

    def plan(self, seed: int, epoch_index: int, batch_size: int) -> list[np.ndarray]:
        """The epoch's batches as arrays of global sample indices."""
        if not self.shuffle:
            end = len(self.indices) // batch_size * batch_size if self.drop_last else len(self.indices)
            return [self.indices[b:b + batch_size] for b in range(0, end, batch_size)]
        rng = _epoch_rng(seed, epoch_index)
        shards = sorted(self._by_shard)
        shards = [shards[i] for i in rng.permutation(len(shards))]
        out, carry = [], np.zeros(0, np.int64)
        for g in range(0, len(shards), self.pool_shards):
            pool = np.concatenate([carry] + [self._by_shard[s] for s in shards[g:g + self.pool_shards]])
            pool = pool[rng.permutation(len(pool))]
            full = len(pool) // batch_size * batch_size
            out.extend(pool[b:b + batch_size] for b in range(0, full, batch_size))
            carry = pool[full:]
        if len(carry) and not self.drop_last:
            out.append(carry)
        return out

    def shard_arrays(self, i: int) -> dict[str, np.ndarray]:
        """Shard `i`'s `depth` (quantised, `(n, H, W) uint16`) and `label` (`(n, L)`): the stored label
        here; `graspbench.model.targets.TargetSource` computes another."""
        return self.dataset.load_shard(i, keys=("depth", "label"))

    def epoch(self, seed: int, epoch_index: int, batch_size: int, start: int = 0) -> Iterator[tuple]:
        from graspbench.dataset import dequantize_depth

        plan = self.plan(seed, epoch_index, batch_size)[start:]
        shard_of = [np.searchsorted(self._offsets, b, side="right") - 1 for b in plan]
        last_use: dict[int, int] = {}
        for i, s in enumerate(shard_of):
            for si in np.unique(s):
                last_use[int(si)] = i
        cache: dict[int, dict[str, np.ndarray]] = {}
        for i, (rows, s) in enumerate(zip(plan, shard_of)):
            for si in np.unique(s):
                if int(si) not in cache:
                    cache[int(si)] = self.shard_arrays(int(si))
            depth = np.empty((len(rows),) + cache[int(s[0])]["depth"].shape[1:] + (1,), np.float32)
            label = np.empty((len(rows),) + cache[int(s[0])]["label"].shape[1:], np.float32)
            for si in np.unique(s):
                k = np.flatnonzero(s == si)
                r = rows[k] - self._offsets[si]
                A = cache[int(si)]
                depth[k, ..., 0] = dequantize_depth(A["depth"][r])
                label[k] = A["label"][r]
            for si in [si for si in cache if last_use[si] <= i]:
                del cache[si]
            yield depth, label, {"index": rows}

    def describe(self) -> dict[str, Any]:
        m = self.dataset.manifest
        return {"kind": "dataset", "name": self.name, "path": str(self.dataset.path), "samples": self.num_samples,
                "dataset_samples": len(self.dataset), "task": m.get("task"), "task_hash": m.get("task_hash"),
                "dataset_hash": m.get("dataset_hash"), "pool_shards": self.pool_shards}


def synthetic_arrays(n: int, height: int = 200, width: int = 200, seed: int = 0,
                     fovy_deg: float = 55.0) -> tuple[np.ndarray, np.ndarray]:
    """A generated toy set (NOT the paper's data: for smoke tests and `train --synthetic N`).

    Each image shows one elliptical dome at depth z ∈ [0.37, 0.47] m in front of an empty background
    (0), seen by a pinhole camera (fovy, square pixels, principal point at the centre); its label is
    the dome's centre (x, y, z + 0.02 m) and (roll, pitch, yaw) = (0, 0, the ellipse's orientation in
    (−π/2, π/2]). Returns depth `(n, H, W, 1) float32` m and label `(n, 6) float32`.
    """
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0x5E7,)))
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    z = rng.uniform(0.37, 0.47, n)
    a = rng.uniform(0.03, 0.07, n)                       # semi-axes, m
    b = a * rng.uniform(0.35, 0.8, n)
    yaw = rng.uniform(-math.pi / 2, math.pi / 2, n)
    half_w, half_h = 0.5 * width / f * z, 0.5 * height / f * z  # half the view at depth z, m
    x = rng.uniform(-1, 1, n) * np.maximum(half_w - a, 0) * 0.8
    y = rng.uniform(-1, 1, n) * np.maximum(half_h - a, 0) * 0.8
    u = (np.arange(width) + 0.5 - 0.5 * width)[None, None, :] / f   # x/z per pixel column
    v = (np.arange(height) + 0.5 - 0.5 * height)[None, :, None] / f
    X = u * z[:, None, None] - x[:, None, None]
    Y = v * z[:, None, None] - y[:, None, None]
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    r2 = ((c * X + s * Y) / a[:, None, None]) ** 2 + ((-s * X + c * Y) / b[:, None, None]) ** 2
    dome = np.sqrt(np.clip(1 - r2, 0, None)) * b[:, None, None]
    depth = np.where(r2 < 1, z[:, None, None] - dome, 0.0).astype(np.float32)[..., None]
    label = np.stack([x, y, z + 0.02, np.zeros(n), np.zeros(n), yaw], axis=1).astype(np.float32)
    return depth, label


def _unpack(batch) -> tuple[np.ndarray, np.ndarray, dict]:
    if hasattr(batch, "depth"):
        depth, label, meta = batch.depth, batch.label, getattr(batch, "meta", None)
    elif isinstance(batch, dict):
        depth, label, meta = batch["depth"], batch["label"], batch.get("meta")
    else:
        depth, label = batch[0], batch[1]
        meta = batch[2] if len(batch) > 2 else None
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[..., None]
    return depth, np.asarray(label, dtype=np.float32), dict(meta) if meta is not None else {}


def _sample_name(meta: dict, i: int) -> str:
    for key in ("index", "sample_index"):
        if key in meta:
            extra = f", object {meta['object'][i]}" if "object" in meta and key == "sample_index" else ""
            return f"sample {i} of the batch (dataset {key} {int(np.asarray(meta[key])[i])}{extra})"
    return f"sample {i} of the batch"


# ---------------------------------------------------------------------- background reader
@dataclass
class _Item:
    epoch: int
    position: int          # batch index within the epoch
    depth: np.ndarray
    label: np.ndarray
    meta: dict
    bad: str | None        # why the batch must not be trained on


class _Prefetcher:
    """Reads batches in a background thread, `depth` ahead; exceptions come out of `next()`."""

    _END = object()

    def __init__(self, items: Iterator[_Item], depth: int):
        self._q: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._items = items
        self._thread = threading.Thread(target=self._run, name="graspbench-batch-reader", daemon=True)
        self._thread.start()

    def _put(self, obj) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(obj, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for item in self._items:
                if not self._put(item):
                    return
            self._put(self._END)
        except BaseException as exc:  # handed to the consumer
            self._put(exc)

    def next(self) -> _Item | None:
        obj = self._q.get()
        if obj is self._END:
            return None
        if isinstance(obj, BaseException):
            raise obj
        return obj

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)


def _takes_start(source) -> bool:
    try:
        return "start" in inspect.signature(source.epoch).parameters
    except (TypeError, ValueError):
        return False


def _stream(source, seed: int, batch_size: int, start_epoch: int, start_position: int, shape: tuple[int, int],
            put_on_device: Callable | None, label_width: int = 6) -> Iterator[_Item]:
    """Batches from `start_epoch`/`start_position` on, epoch after epoch (full batches only); labels
    `(batch_size, label_width)` (`LossConfig.label_width`)."""
    for e in itertools.count(start_epoch):
        skip = start_position if e == start_epoch else 0
        if skip and _takes_start(source):
            it = source.epoch(seed, e, batch_size, start=skip)
        else:
            it = itertools.islice(source.epoch(seed, e, batch_size), skip, None)
        pos, produced = skip, 0
        for batch in it:
            depth, label, meta = _unpack(batch)
            if depth.shape[0] != batch_size:
                pos += 1
                continue
            if depth.shape[1:] != (*shape, 1) or label.shape != (batch_size, label_width):
                raise TrainingError(f"epoch {e}, batch {pos}: expected depth ({batch_size}, {shape[0]}, {shape[1]}, 1) "
                                    f"and label ({batch_size}, {label_width}), got {depth.shape} and {label.shape}")
            bad = None
            ok_d = np.isfinite(depth).reshape(batch_size, -1).all(axis=1)
            ok_l = np.isfinite(label).all(axis=1)
            if not ok_d.all():
                bad = f"depth has NaN/inf at {_sample_name(meta, int(np.flatnonzero(~ok_d)[0]))}"
            elif not ok_l.all():
                bad = f"label has NaN/inf at {_sample_name(meta, int(np.flatnonzero(~ok_l)[0]))}"
            if bad is None and put_on_device is not None:
                depth, label = put_on_device(depth), put_on_device(label)
            yield _Item(e, pos, depth, label, meta, bad)
            pos += 1
            produced += 1
        if produced == 0 and skip == 0:
            raise TrainingError(f"the data source yields no full batch of {batch_size} in epoch {e} "
                                f"({source.num_samples} samples)")
