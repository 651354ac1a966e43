"""Training (Flax examples style): `create_train_state`, `train_step`, `train_and_evaluate(config, workdir, source)`.

    from graspbench.model import get_config
    from graspbench.model.train import DatasetSource, train_and_evaluate
    train, val = DatasetSource.split(Dataset(path), val_fraction=0.05, seed=0)
    result = train_and_evaluate(get_config("cpu"), workdir, train, val_source=val, resume=True,
                                progress=print)

Data: any `BatchSource` — an object with
    num_samples: int                                  samples in one epoch
    epoch(seed: int, epoch_index: int, batch_size: int) -> Iterator[batch]
                                                      one shuffled pass; a pure function of its
                                                      arguments; should yield num_samples // batch_size
                                                      full batches (shorter batches are skipped)
and a batch is `(depth, label[, meta])` or has `.depth`/`.label` (e.g. `graspbench.dataset.Batch`):
    depth  (B, H, W, 1) float32, m, along the optical axis (0 = background); (B, H, W) is accepted
    label  (B, 6) float32: (x, y, z) m, (roll, pitch, yaw) rad of the GCP, camera frame
    meta   optional dict; meta["index"] or meta["sample_index"] `(B,)` names samples in error messages
Optionally `epoch(..., start=k)` skips the first k batches cheaply (used on resume; otherwise they are
read and dropped), and `describe() -> dict` (recorded in train_info.json). `DatasetSource` (the sharded
dataset of `graspbench.dataset`, never more than a few shards in memory) and `ArraySource` (in-memory
arrays: tests, `synthetic_arrays`) implement it.

Determinism and resume: the batch at step s is batch `p` of epoch `e` of the source, with (e, p)
advancing one batch per step; `epoch(seed, e, …)` depends on nothing else, parameters are initialised
from `train.seed`, and a checkpoint holds params, Adam state, step, RNG and (e, p). So a run resumed
from a checkpoint computes the same steps, bit for bit on the same device, as one never interrupted.

Reading runs in a background thread (`train.prefetch_batches` batches ahead), which also checks every
batch: NaN or ±inf in depth or label stops training with a `BadBatchError` naming the step and the
sample, before the batch reaches the optimizer.

The library never prints: `progress(TrainProgress)` is called after each logged step (every
`train.log_every_steps`), validation and checkpoint. Files in `workdir` (see graspbench.model.checkpoint):
config.json, train_info.json, training_depth.json (the training images' mean object depth:
Z-compensation's target, graspbench.training_depth), metrics_steps.csv (one row per step), metrics_epochs.csv (one row per
validation: per epoch, every `val_every_steps`, and at the end), metrics.json (both), loss_curve.png,
checkpoints/, params.msgpack.
"""

from __future__ import annotations

import csv
import inspect
import io
import itertools
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Protocol

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from graspbench.errors import GraspbenchError
from graspbench.io import atomic_write_json, atomic_write_text, folder_lock
from graspbench.model import checkpoint as ckpt
from graspbench.model.config import Config
from graspbench.model.dcnn import build_model, init_params
from graspbench.model.loss import geodesic_angle, loss_terms, rotation_distance, safe_norm

STEP_FIELDS = ("step", "epoch", "loss", "dpos", "drot", "pos_err_mm", "rot_err_deg", "grad_norm", "lr",
               "images_per_s", "wall_s")
EPOCH_FIELDS = ("epoch", "step", "train_loss", "train_pos_err_mm", "train_rot_err_deg", "val_loss", "val_dpos",
                "val_drot", "val_pos_err_mm", "val_rot_err_deg", "val_samples", "wall_s")


class TrainingError(GraspbenchError, RuntimeError):
    """Training cannot start or continue (bad data source, mismatched resume, ...)."""


class BadBatchError(TrainingError, ValueError):
    """A batch holds NaN or ±inf; it was not trained on."""


# ---------------------------------------------------------------------- data sources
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
    """In-memory arrays as a `BatchSource`. depth `(N, H, W[, 1]) float32 m`, label `(N, 6)`;
    `indices` selects the samples of this source (e.g. one side of `split_indices`)."""

    def __init__(self, depth, label, indices=None, shuffle: bool = True, drop_last: bool = True, name: str = "arrays"):
        depth = np.asarray(depth, dtype=np.float32)
        self.depth = depth if depth.ndim == 4 else depth[..., None]
        self.label = np.asarray(label, dtype=np.float32)
        if len(self.depth) != len(self.label) or self.label.shape[1:] != (6,):
            raise TrainingError(f"{name}: need depth (N, H, W[, 1]) and label (N, 6), got {depth.shape} and {self.label.shape}")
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
                    cache[int(si)] = self.dataset.load_shard(int(si), keys=("depth", "label"))
            depth = np.empty((len(rows),) + cache[int(s[0])]["depth"].shape[1:] + (1,), np.float32)
            label = np.empty((len(rows), 6), np.float32)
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
            put_on_device: Callable | None) -> Iterator[_Item]:
    """Batches from `start_epoch`/`start_position` on, epoch after epoch (full batches only)."""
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
            if depth.shape[1:] != (*shape, 1) or label.shape != (batch_size, 6):
                raise TrainingError(f"epoch {e}, batch {pos}: expected depth ({batch_size}, {shape[0]}, {shape[1]}, 1) "
                                    f"and label ({batch_size}, 6), got {depth.shape} and {label.shape}")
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


# ---------------------------------------------------------------------- state, optimizer, steps
@flax.struct.dataclass
class TrainState:
    """step: () int32; params: the DCNN's float32 pytree; opt_state: optax Adam state;
    rng: (2,) uint32 key data (`jax.random.key_data`), split for anything random."""

    step: Any
    params: Any
    opt_state: Any
    rng: Any


def total_steps(cfg: Config, num_samples: int) -> int:
    """`train.num_steps`, or `num_epochs` × (num_samples // batch_size)."""
    t = cfg.train
    return t.num_steps if t.num_steps > 0 else t.num_epochs * max(num_samples // t.batch_size, 1)


def learning_rate_schedule(cfg: Config, steps: int):
    t = cfg.train
    if t.lr_schedule == "constant":
        return optax.constant_schedule(t.learning_rate)
    if t.lr_schedule == "cosine":
        return optax.cosine_decay_schedule(t.learning_rate, max(steps, 1), alpha=t.lr_final_fraction)
    return optax.warmup_cosine_decay_schedule(0.0, t.learning_rate, max(t.warmup_steps, 1), max(steps, t.warmup_steps + 1),
                                              end_value=t.learning_rate * t.lr_final_fraction)


def make_optimizer(cfg: Config, steps: int):
    """optax Adam with the configured schedule (and global-norm clipping if `grad_clip_norm` > 0)."""
    t = cfg.train
    adam = optax.adam(learning_rate_schedule(cfg, steps), b1=t.adam_b1, b2=t.adam_b2, eps=t.adam_eps)
    return optax.chain(optax.clip_by_global_norm(t.grad_clip_norm), adam) if t.grad_clip_norm > 0 else adam


def create_train_state(cfg: Config, steps: int = 1):
    """Fresh state: parameters initialised from `train.seed`, Adam state, step 0."""
    key = jax.random.key(cfg.train.seed)
    key, init_key = jax.random.split(key)
    params = init_params(cfg, init_key)
    tx = make_optimizer(cfg, steps)
    return TrainState(step=jnp.zeros((), jnp.int32), params=params, opt_state=tx.init(params), rng=jax.random.key_data(key))


def make_train_step(cfg: Config, steps: int):
    """`train_step(state, depth (B, H, W, 1), label (B, 6)) -> (state, metrics)`, jit-compiled, the
    state donated. metrics: loss, dpos, drot, pos_err_mm, rot_err_deg, grad_norm, lr (scalars)."""
    model = build_model(cfg)
    tx = make_optimizer(cfg, steps)
    schedule = learning_rate_schedule(cfg, steps)

    def train_step(state, depth, label):
        def loss_of(params):
            terms = loss_terms(model.apply({"params": params}, depth), label, cfg.loss)
            return terms.loss, terms

        (_, terms), grads = jax.value_and_grad(loss_of, has_aux=True)(state.params)
        updates, opt_state = tx.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        metrics = dict(terms._asdict(), grad_norm=optax.tree.norm(grads), lr=schedule(state.step))
        return state.replace(step=state.step + 1, params=params, opt_state=opt_state), metrics

    return jax.jit(train_step, donate_argnums=(0,))


def make_eval_step(cfg: Config):
    """`eval_step(params, depth, label, weights (B,)) -> sums` (jit): weighted sums of the position
    error (m), rotation distance of the loss variant (rad), geodesic error (rad), and the weight."""
    model = build_model(cfg)

    def eval_step(params, depth, label, weights):
        pred = model.apply({"params": params}, depth).astype(jnp.float32)
        pos = safe_norm(pred[:, :3] - label[:, :3])
        rot = rotation_distance(pred[:, 3:], label[:, 3:], cfg.loss.variant)
        geo = geodesic_angle(pred[:, 3:], label[:, 3:])
        return {"pos": jnp.sum(weights * pos), "rot": jnp.sum(weights * rot), "geo": jnp.sum(weights * geo),
                "n": jnp.sum(weights)}

    return jax.jit(eval_step)


def evaluate(cfg: Config, params, source, eval_step=None, max_batches: int = 0) -> dict[str, float]:
    """The loss and errors over a whole source (unshuffled; a short last batch is padded with
    weight 0, so one compiled shape serves all): loss, dpos, drot (the paper's formula over all
    samples), pos_err_mm, rot_err_deg (geodesic), samples."""
    eval_step = eval_step or make_eval_step(cfg)
    B = cfg.train.batch_size
    sums = {"pos": 0.0, "rot": 0.0, "geo": 0.0, "n": 0.0}
    for k, batch in enumerate(source.epoch(cfg.train.seed, 0, B)):
        if max_batches and k >= max_batches:
            break
        depth, label, meta = _unpack(batch)
        n = len(depth)
        if not (np.isfinite(depth).all() and np.isfinite(label).all()):
            raise BadBatchError(f"validation batch {k}: NaN/inf in depth or label")
        w = np.ones(B, np.float32)
        if n < B:
            depth = np.concatenate([depth, np.zeros((B - n,) + depth.shape[1:], np.float32)])
            label = np.concatenate([label, np.tile(label[:1], (B - n, 1))])
            w[n:] = 0
        out = eval_step(params, depth, label, w)
        for key, v in out.items():
            sums[key] += float(v)
    n = max(sums["n"], 1e-12)
    dpos = (sums["pos"] / n / cfg.loss.theta) ** 2
    drot = (sums["rot"] / n / cfg.loss.omega) ** 2
    return {"loss": dpos + drot, "dpos": dpos, "drot": drot, "pos_err_mm": 1000 * sums["pos"] / n,
            "rot_err_deg": math.degrees(sums["geo"] / n), "samples": int(sums["n"])}


# ---------------------------------------------------------------------- the loop
@dataclass
class TrainProgress:
    """What the loop reports. kind: "start", "step", "eval", "checkpoint", "done"."""

    kind: str
    step: int
    total_steps: int
    epoch: int
    images_per_s: float
    seconds_left: float
    elapsed_s: float
    metrics: dict[str, float] = field(default_factory=dict)
    message: str = ""


@dataclass
class TrainResult:
    workdir: Path
    steps: int
    final_step_metrics: dict[str, float]
    final_val: dict[str, float] | None
    images_per_s: float
    elapsed_s: float
    resumed_from: int | None


class _Metrics:
    """Step and epoch rows, streamed to CSV and summarised in metrics.json."""

    def __init__(self, workdir: Path, resume_step: int | None, epoch_rows: int = 0):
        self.workdir = workdir
        self.steps_csv = workdir / "metrics_steps.csv"
        self.epochs_csv = workdir / "metrics_epochs.csv"
        self.step_rows: list[dict[str, float]] = []
        self.epoch_rows: list[dict[str, float]] = []
        if resume_step is not None:  # keep what the restored state had done, drop the rest
            self.step_rows = [r for r in _read_csv(self.steps_csv) if r["step"] <= resume_step]
            self.epoch_rows = _read_csv(self.epochs_csv)[:epoch_rows]
        for path, rows, fields_ in ((self.steps_csv, self.step_rows, STEP_FIELDS), (self.epochs_csv, self.epoch_rows, EPOCH_FIELDS)):
            atomic_write_text(path, _csv_text(rows, fields_, header=True))
        self._fs = open(self.steps_csv, "a", newline="")
        self._fe = open(self.epochs_csv, "a", newline="")

    def add_steps(self, rows: list[dict[str, float]]) -> None:
        self.step_rows.extend(rows)
        self._fs.write(_csv_text(rows, STEP_FIELDS, header=False))
        self._fs.flush()

    def add_epoch(self, row: dict[str, float]) -> None:
        self.epoch_rows.append(row)
        self._fe.write(_csv_text([row], EPOCH_FIELDS, header=False))
        self._fe.flush()

    def train_means(self, since_step: int) -> dict[str, float]:
        rows = [r for r in self.step_rows if r["step"] > since_step]
        if not rows:
            return {}
        return {k: float(np.mean([r[k] for r in rows])) for k in ("loss", "pos_err_mm", "rot_err_deg")}

    def write_json(self, extra: dict[str, Any]) -> None:
        atomic_write_json(self.workdir / "metrics.json", {**extra, "steps": self.step_rows, "epochs": self.epoch_rows})

    def close(self) -> None:
        self._fs.close()
        self._fe.close()


def _csv_text(rows, fields_, header: bool) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields_), extrasaction="ignore", lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                out.append({k: (int(v) if k in ("step", "epoch", "val_samples") else float(v)) for k, v in row.items() if v != ""})
            except ValueError:
                continue
    return out


def plot_loss_curve(workdir: str | Path, step_rows, epoch_rows, title: str = "") -> Path:
    """loss_curve.png: training loss per step (and validation loss), position and rotation errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    s = np.array([r["step"] for r in step_rows])
    ve = [r for r in epoch_rows if "val_loss" in r]
    for ax, key, vkey, label in ((axes[0], "loss", "val_loss", "loss ΔPos + ΔRot"),
                                 (axes[1], "pos_err_mm", "val_pos_err_mm", "position error, mm"),
                                 (axes[2], "rot_err_deg", "val_rot_err_deg", "rotation error (geodesic), °")):
        if len(s):
            y = np.array([r[key] for r in step_rows])
            ax.plot(s, y, lw=0.6, alpha=0.5, color="C0", label="train (per step)")
            k = max(1, len(y) // 50)
            if k > 1:
                ax.plot(s[k - 1:], np.convolve(y, np.ones(k) / k, mode="valid"), color="C0", label=f"train ({k}-step mean)")
        if ve:
            ax.plot([r["step"] for r in ve], [r[vkey] for r in ve], "o-", color="C1", label="validation")
        ax.set_xlabel("step")
        ax.set_title(label, fontsize=10)
        if key == "loss":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    from graspbench.viz import save_figure

    return save_figure(fig, Path(workdir) / "loss_curve.png", dpi=90)


def _same_except_length(a: Config, b: Config) -> bool:
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d["train"] = {k: v for k, v in d["train"].items() if k not in ("num_steps", "num_epochs")}
    return da == db


def train_and_evaluate(cfg: Config, workdir: str | Path, source, *, val_source=None, resume: bool = False,
                       progress: Callable[[TrainProgress], None] | None = None, camera=None,
                       info: dict[str, Any] | None = None, stop_after: int | None = None) -> TrainResult:
    """Train `cfg` on `source` (a `BatchSource`), validate on `val_source`, write everything to `workdir`.

    resume: continue from the latest checkpoint in `workdir` (its config must equal `cfg` except for
    the training length); without it an existing checkpoint is an error. `stop_after`: end this call
    after that many total steps (as if interrupted: a checkpoint is written; used by tests and by
    callers that train in slices). `camera`: intrinsics of the images, saved as camera.json.
    Returns a `TrainResult`; raises `TrainingError`/`BadBatchError`/`CheckpointError`.
    """
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    t = cfg.train
    steps = total_steps(cfg, source.num_samples)
    if source.num_samples < t.batch_size:
        raise TrainingError(f"the training source has {source.num_samples} samples, fewer than one batch of {t.batch_size}")
    with folder_lock(workdir):
        existing = ckpt.latest_step(workdir)
        if existing is not None and not resume:
            raise TrainingError(f"{workdir}: holds checkpoints (latest step {existing}); pass resume=True "
                                f"(CLI --resume) to continue, or choose another workdir")
        if resume and existing is not None:
            old = ckpt.read_config(workdir)
            if not _same_except_length(old, cfg):
                raise TrainingError(f"{workdir}: its config.json differs from this configuration; resume needs the "
                                    f"same configuration (only train.num_steps/num_epochs may change)")
        ckpt.write_config(workdir, cfg)
        if camera is not None:
            ckpt.write_camera(workdir, camera)
        depth_stat = _training_depth(source)
        if depth_stat is not None:  # Z-compensation's target when the model is evaluated
            from graspbench import training_depth

            training_depth.write(workdir, depth_stat)
        atomic_write_json(workdir / "train_info.json", {
            "config": cfg.name, "total_steps": steps, "source": _describe(source),
            "val_source": _describe(val_source) if val_source is not None else None,
            "jax": jax.__version__, "device": str(jax.devices()[0]), "backend": jax.default_backend(),
            **(info or {})})
        return _train_locked(cfg, workdir, source, val_source, resume and existing is not None, steps, progress, stop_after)


def _training_depth(source) -> dict[str, Any] | None:
    """The mean object depth of the images a model is trained on (`graspbench.training_depth`): a
    dataset's (its manifest, all its images), or a set in memory's; None for other sources."""
    from graspbench import training_depth

    if isinstance(source, DatasetSource):
        return training_depth.from_dataset(source.dataset.path)
    if isinstance(source, ArraySource):
        return training_depth.from_images(source.depth[source.indices], {"kind": "images in memory", "name": source.name,
                                                         "images": int(source.num_samples)})
    return None


def _describe(source) -> dict[str, Any]:
    d = source.describe() if hasattr(source, "describe") else {"kind": type(source).__name__}
    return {**d, "samples": int(source.num_samples)}


def _train_locked(cfg, workdir, source, val_source, resume, steps, progress, stop_after) -> TrainResult:
    t = cfg.train
    B = t.batch_size
    spe = source.num_samples // B
    state = create_train_state(cfg, steps)
    epoch, position, resumed_from, wall_before, epoch_rows = 0, 0, None, 0.0, 0
    if resume:
        state, meta = ckpt.restore(workdir, state, keep=t.keep_checkpoints)
        epoch, position = int(meta["epoch"]), int(meta["batch_in_epoch"])
        resumed_from, wall_before = int(state.step), float(meta.get("wall_s", 0.0))
        epoch_rows = int(meta.get("epoch_rows", 0))
    metrics = _Metrics(workdir, resumed_from, epoch_rows)
    train_step = make_train_step(cfg, steps)
    eval_step = make_eval_step(cfg) if val_source is not None else None
    end_step = steps if stop_after is None else min(steps, int(stop_after))
    device = jax.devices()[0]
    t0 = time.perf_counter()
    clock: dict[str, float | int] = {"t": 0.0, "n": -1}   # rate over the steps after the first (compiling) one
    pending: list[tuple[int, int, Any]] = []
    last_val: dict[str, float] | None = None
    last_epoch_step = metrics.epoch_rows[-1]["step"] if metrics.epoch_rows else 0
    int_step = int(state.step)
    saved_step = int_step if resume else -1

    def elapsed() -> float:
        return wall_before + time.perf_counter() - t0

    def rate() -> float:
        n = int(clock["n"])
        return n * B / max(time.perf_counter() - float(clock["t"]), 1e-9) if n > 0 else 0.0

    def report(kind: str, m: dict[str, float] | None = None, message: str = "") -> None:
        if progress is not None:
            r = rate()
            left = (end_step - int_step) * B / r if r > 0 else float("nan")
            progress(TrainProgress(kind, int_step, steps, epoch, r, left, elapsed(), dict(m or {}), message))

    def flush() -> dict[str, float]:
        if not pending:
            return {}
        values = jax.device_get([m for _, _, m in pending])
        r = rate()
        rows = [{"step": s, "epoch": e, **{k: float(v) for k, v in vals.items()}, "images_per_s": r, "wall_s": elapsed()}
                for (s, e, _), vals in zip(pending, values)]
        pending.clear()
        metrics.add_steps(rows)
        return rows[-1]

    def validate(ep: int) -> None:
        nonlocal last_val, last_epoch_step
        flush()
        row: dict[str, float] = {"epoch": ep, "step": int_step, "wall_s": elapsed()}
        row.update({f"train_{k}": v for k, v in metrics.train_means(last_epoch_step).items()})
        if val_source is not None:
            last_val = evaluate(cfg, state.params, val_source, eval_step, t.val_max_batches)
            row.update({"val_loss": last_val["loss"], "val_dpos": last_val["dpos"], "val_drot": last_val["drot"],
                        "val_pos_err_mm": last_val["pos_err_mm"], "val_rot_err_deg": last_val["rot_err_deg"],
                        "val_samples": last_val["samples"]})
        metrics.add_epoch(row)
        last_epoch_step = int_step
        report("eval", row)

    def save() -> None:
        nonlocal saved_step
        flush()
        meta = {"step": int_step, "epoch": epoch, "batch_in_epoch": position, "samples_seen": int_step * B,
                "epoch_rows": len(metrics.epoch_rows), "wall_s": elapsed(), "total_steps": steps, "config": cfg.name}
        ckpt.save(mngr, state, meta)
        ckpt.export_params(workdir, state.params)
        metrics.write_json({"config": cfg.name, "total_steps": steps, "last_checkpoint": int_step})
        saved_step = int_step
        report("checkpoint", message=f"checkpoint at step {int_step}")

    mngr = ckpt.manager(workdir, t.keep_checkpoints)
    reader = _Prefetcher(_stream(source, t.seed, B, epoch, position, cfg.model.input_shape,
                                 lambda a: jax.device_put(a, device)), t.prefetch_batches)
    report("start", message=f"{'resuming at' if resume else 'starting'} step {int_step} of {steps}: "
                            f"{source.num_samples} training samples, {spe} steps per epoch, batch {B}, "
                            f"device {device.platform}")
    last_row: dict[str, float] = {}
    try:
        while int_step < end_step:
            item = reader.next()
            if item is None:
                raise TrainingError("the data source ended")
            if item.bad:
                raise BadBatchError(f"step {int_step + 1} (epoch {item.epoch}, batch {item.position}): {item.bad}; "
                                    f"not trained on — fix or rebuild the data")
            if item.epoch != epoch:  # the previous epoch is complete
                validate(epoch)
                epoch = item.epoch
            state, m = train_step(state, item.depth, item.label)
            int_step += 1
            position = item.position + 1
            pending.append((int_step, item.epoch, m))
            if int(clock["n"]) < 0:
                jax.block_until_ready(m)
                clock["t"], clock["n"] = time.perf_counter(), 0
            else:
                clock["n"] = int(clock["n"]) + 1
            if int_step % t.log_every_steps == 0 or int_step == end_step:
                last_row = flush() or last_row
                report("step", last_row)
            if t.val_every_steps and int_step % t.val_every_steps == 0 and int_step < steps:
                validate(epoch)
            if int_step % t.checkpoint_every_steps == 0 and int_step < end_step:
                save()
        last_row = flush() or last_row
        done = int_step >= steps
        if done and (not metrics.epoch_rows or metrics.epoch_rows[-1]["step"] != int_step):
            validate(epoch)
        if saved_step != int_step:
            save()
        if done:
            plot_loss_curve(workdir, metrics.step_rows, metrics.epoch_rows,
                            title=f"{cfg.name}: {int_step} steps × {B} images")
            metrics.write_json({"config": cfg.name, "total_steps": steps, "last_checkpoint": int_step,
                                "final_val": last_val, "images_per_s": rate()})
            report("done", last_row, message=f"finished {int_step} steps")
    finally:
        reader.close()
        metrics.close()
        mngr.close()
    return TrainResult(workdir, int_step, last_row, last_val, rate(), elapsed(), resumed_from)
