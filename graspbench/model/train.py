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
import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
import optax

from graspbench.io import atomic_write_json, atomic_write_text, folder_lock
from graspbench.model import checkpoint as ckpt
from graspbench.model.config import Config
from graspbench.model.dcnn import build_model
from graspbench.model.hypotheses import multi_loss_terms, selected_errors
from graspbench.model.loss import geodesic_angle, loss_terms, rotation_distance, safe_norm
from graspbench.model.sources import (  # noqa: F401 - re-exported: the data sources are part of train's API
    ArraySource,
    BadBatchError,
    BatchSource,
    DatasetSource,
    TrainingError,
    _Prefetcher,
    _stream,
    _unpack,
    split_indices,
    synthetic_arrays,
)
from graspbench.model.state import (  # noqa: F401 - re-exported
    TrainState,
    create_train_state,
    learning_rate_schedule,
    make_optimizer,
    total_steps,
)

STEP_FIELDS = ("step", "epoch", "loss", "dpos", "drot", "pos_err_mm", "rot_err_deg", "grad_norm", "lr",
               "images_per_s", "wall_s")
EPOCH_FIELDS = ("epoch", "step", "train_loss", "train_pos_err_mm", "train_rot_err_deg", "val_loss", "val_dpos",
                "val_drot", "val_pos_err_mm", "val_rot_err_deg", "val_samples", "wall_s")


# ---------------------------------------------------------------------- steps
def make_train_step(cfg: Config, steps: int):
    """`train_step(state, depth (B, H, W, 1), label (B, 6)) -> (state, metrics)`, jit-compiled, the
    state donated. metrics: loss, dpos, drot, pos_err_mm, rot_err_deg, grad_norm, lr (scalars)."""
    model = build_model(cfg)
    tx = make_optimizer(cfg, steps)
    schedule = learning_rate_schedule(cfg, steps)

    terms_of = multi_loss_terms if cfg.model.head == "multi" else loss_terms

    def train_step(state, depth, label):
        def loss_of(params):
            terms = terms_of(model.apply({"params": params}, depth), label, cfg.loss)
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
        if cfg.model.head == "multi":  # the most confident hypothesis against the target nearest it
            pos, geo = selected_errors(pred, label, cfg.loss)
            rot = geo
        else:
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
                                 lambda a: jax.device_put(a, device), cfg.loss.label_width(cfg.model.head)),
                         t.prefetch_batches)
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
