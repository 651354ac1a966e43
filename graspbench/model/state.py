"""The training state (`TrainState`), its optimizer and learning-rate schedule, and a fresh state
from a configuration: what `graspbench.model.train` steps and `graspbench.model.checkpoint` saves and
restores (both import it from here, neither from the other)."""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from graspbench.model.config import Config
from graspbench.model.dcnn import init_params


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
