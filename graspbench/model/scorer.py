"""The learned grasp scorer (method `dcnn-score`): a small CNN that reads what a grasp candidate sees
(`graspbench.candidates.height_maps`: `(N, n, n, 2) float32`) and predicts the probability that the
executed candidate holds under the headline measure (force closure of displaced copies, colliding
copies as failures; `graspbench.scorer_dataset`).

    conv 3×3/16 ─ ReLU ─ max-pool 2 ─ conv 3×3/32 ─ ReLU ─ max-pool 2 ─ conv 3×3/32 ─ ReLU
      ─ dense 64 ─ ReLU ─ dense 1 (logit)

Loss: binary cross-entropy against the copies' force-closure rate (a soft label in [0, 1]). Training:
Adam with cosine decay, `ScorerConfig` (every constant, the seed included), validation on held-out
training objects, written to a model folder: scorer.json (config + data key), params.msgpack,
metrics.csv (one row per epoch), loss_curve.png. Resumable at epoch granularity (`resume=True`
continues from the last saved epoch's parameters and optimizer state).
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization

SCORER_FILE = "scorer.json"
PARAMS_FILE = "params.msgpack"
STATE_FILE = "train_state.msgpack"


@dataclass(frozen=True)
class ScorerConfig:
    grid: int = 24
    conv: tuple[int, ...] = (16, 32, 32)  # the shipped table1-score (32/64/64, dense 128: 58.5 % vs 62.1 % val)
    dense: int = 64
    seed: int = 0
    batch_size: int = 128
    epochs: int = 12
    learning_rate: float = 2e-3
    weight_decay: float = 1e-4
    val_objects: tuple[str, ...] = ("golf_ball", "gelatin_box", "tuna_fish_can")
    augment_flip: bool = False  # the hand is not mirror-symmetric: no flips

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ScorerConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"scorer config: unknown fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


class ScorerNet(nn.Module):
    """`(B, n, n, 2) float32` → `(B,) float32` logits."""

    cfg: ScorerConfig = field(default_factory=ScorerConfig)

    @nn.compact
    def __call__(self, x):
        for i, f in enumerate(self.cfg.conv):
            x = nn.relu(nn.Conv(f, (3, 3), padding="SAME", name=f"conv{i + 1}")(x))
            if i < len(self.cfg.conv) - 1:
                x = nn.max_pool(x, (2, 2), (2, 2))
        x = x.reshape((x.shape[0], -1))
        x = nn.relu(nn.Dense(self.cfg.dense, name="dense")(x))
        return nn.Dense(1, name="out")(x)[:, 0]


def bce(logits: jax.Array, target: jax.Array) -> jax.Array:
    """Mean binary cross-entropy of `(B,)` logits against soft targets in [0, 1]."""
    return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, target))


def _split(objects: np.ndarray, val_objects) -> tuple[np.ndarray, np.ndarray]:
    v = np.isin(objects, list(val_objects))
    idx = np.arange(len(objects))
    return idx[~v], idx[v]


def _metrics(logits: np.ndarray, target: np.ndarray, view_ids: np.ndarray) -> dict[str, float]:
    """BCE, and how well picking the top-scored candidate of each view does: its mean label, against
    the mean label of all candidates and of the best candidate per view."""
    p = 1 / (1 + np.exp(-logits))
    eps = 1e-7
    loss = float(np.mean(-(target * np.log(p + eps) + (1 - target) * np.log(1 - p + eps))))
    picked, mean_all, best = [], [], []
    for v in np.unique(view_ids):
        rows = np.flatnonzero(view_ids == v)
        picked.append(target[rows[np.argmax(logits[rows])]])
        mean_all.append(target[rows].mean())
        best.append(target[rows].max())
    return {"loss": loss, "picked": float(np.mean(picked)), "mean_candidate": float(np.mean(mean_all)),
            "best_candidate": float(np.mean(best))}


def train(cfg: ScorerConfig, data_path: str | Path, workdir: str | Path, *, resume: bool = False,
          progress: Callable[[str], None] | None = None, info: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train on the labelled candidates at `data_path` (`graspbench.scorer_dataset.build`); write the
    model folder `workdir`. Returns the final metrics (train and validation: loss, picked, …)."""
    data = np.load(data_path)
    X, y = data["maps"].astype(np.float32), data["robustness"].astype(np.float32)
    objects = data["object"].astype(str)
    view_ids = np.char.add(np.char.add(objects, ":"), data["view"].astype(str))
    tr, va = _split(objects, cfg.val_objects)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    model = ScorerNet(cfg)
    params = model.init(jax.random.key(cfg.seed), jnp.zeros((1, cfg.grid, cfg.grid, 2)))["params"]
    steps_per_epoch = max(1, len(tr) // cfg.batch_size)
    tx = optax.adamw(optax.cosine_decay_schedule(cfg.learning_rate, cfg.epochs * steps_per_epoch, 0.02),
                     weight_decay=cfg.weight_decay)
    opt = tx.init(params)
    start_epoch, rows = 0, []
    if resume and (workdir / STATE_FILE).is_file():
        saved = serialization.msgpack_restore((workdir / STATE_FILE).read_bytes())
        params = serialization.from_state_dict(params, saved["params"])
        opt = serialization.from_state_dict(opt, saved["opt"])
        start_epoch = int(saved["epoch"])
        rows = list(csv.DictReader(open(workdir / "metrics.csv")))

    @jax.jit
    def step(params, opt, xb, yb):
        loss, g = jax.value_and_grad(lambda p: bce(model.apply({"params": p}, xb), yb))(params)
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), opt, loss

    apply = jax.jit(lambda p, x: model.apply({"params": p}, x))

    def predict(p, idx):
        return np.concatenate([np.asarray(apply(p, X[idx[b:b + 1024]])) for b in range(0, len(idx), 1024)])

    t0 = time.perf_counter()
    for epoch in range(start_epoch, cfg.epochs):
        rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(epoch,)))
        order = tr[rng.permutation(len(tr))]
        losses = []
        for b in range(steps_per_epoch):
            rows_b = order[b * cfg.batch_size:(b + 1) * cfg.batch_size]
            params, opt, loss = step(params, opt, jnp.asarray(X[rows_b]), jnp.asarray(y[rows_b]))
            losses.append(float(loss))
        row: dict[str, Any] = {"epoch": epoch + 1, "train_loss": float(np.mean(losses)), "wall_s": round(time.perf_counter() - t0, 1)}
        if len(va):
            m = _metrics(predict(params, va), y[va], view_ids[va])
            row.update({f"val_{k}": v for k, v in m.items()})
        rows.append(row)
        (workdir / PARAMS_FILE).write_bytes(serialization.to_bytes(params))
        (workdir / STATE_FILE).write_bytes(serialization.msgpack_serialize(
            {"params": serialization.to_state_dict(params), "opt": serialization.to_state_dict(opt), "epoch": epoch + 1}))
        with open(workdir / "metrics.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[-1]))
            w.writeheader()
            w.writerows(rows)
        if progress is not None:
            progress(f"epoch {epoch + 1}/{cfg.epochs}: " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()
                                                                   if k not in ("epoch",)))
    final = {"train": _metrics(predict(params, tr), y[tr], view_ids[tr]),
             "val": _metrics(predict(params, va), y[va], view_ids[va]) if len(va) else None,
             "samples": {"train": int(len(tr)), "val": int(len(va))}, "seconds": round(time.perf_counter() - t0, 1)}
    (workdir / SCORER_FILE).write_text(json.dumps({"config": cfg.to_dict(), "data": str(Path(data_path).name),
                                                   "data_key": str(data["key"]),
                                                   "data_config": json.loads(str(data["config"])),
                                                   "final": final, **(info or {})}, indent=2, sort_keys=True) + "\n")
    _plot(workdir, rows)
    return final


def _plot(workdir: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [int(r["epoch"]) for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(ep, [float(r["train_loss"]) for r in rows], marker="o", label="train")
    if rows and "val_loss" in rows[0]:
        ax[0].plot(ep, [float(r["val_loss"]) for r in rows], marker="o", label="validation (unseen objects)")
        ax[1].plot(ep, [float(r["val_picked"]) for r in rows], marker="o", label="top-scored candidate")
        ax[1].plot(ep, [float(r["val_mean_candidate"]) for r in rows], ls="--", label="mean candidate")
        ax[1].plot(ep, [float(r["val_best_candidate"]) for r in rows], ls=":", label="best candidate")
    ax[0].set(xlabel="epoch", ylabel="binary cross-entropy")
    ax[1].set(xlabel="epoch", ylabel="force-closure rate of displaced copies")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(workdir / "loss_curve.png", dpi=110)
    plt.close(fig)


class Scorer:
    """A trained scorer from its model folder: `scores(maps (N, n, n, 2)) -> (N,) logits`."""

    def __init__(self, folder: str | Path):
        from graspbench.errors import GraspbenchError

        folder = Path(folder)
        for name in (SCORER_FILE, PARAMS_FILE):
            if not (folder / name).is_file():
                raise GraspbenchError(f"{folder}: scorer model folder without {name}; train one with python -m graspbench "
                                      "train --task table1 --config scorer")
        meta = json.loads((folder / SCORER_FILE).read_text())
        self.cfg = ScorerConfig.from_dict(meta["config"])
        self.data_config = meta["data_config"]
        self.folder = folder
        model = ScorerNet(self.cfg)
        template = model.init(jax.random.key(0), jnp.zeros((1, self.cfg.grid, self.cfg.grid, 2)))["params"]
        self.params = serialization.from_bytes(template, (folder / PARAMS_FILE).read_bytes())
        self._apply = jax.jit(lambda p, x: model.apply({"params": p}, x))

    def scores(self, maps) -> np.ndarray:
        return np.asarray(self._apply(self.params, jnp.asarray(maps, jnp.float32)), dtype=np.float64)
