"""The DCNN of Schmidt et al. 2018 (Fig. 4) in Flax Linen.

    depth (B, H, W, 1) float32 m ─ normalise (x − 0.42 m)·10 ─ [avg-pool ×downsample]
      ─ conv 5×5/64 ─ ReLU ─ max-pool 3×3/2 ─ LRN
      ─ conv 5×5/64 ─ ReLU ─ LRN ─ max-pool 3×3/2
      ─ flatten ─ dense 384 ─ ReLU ─ dense 192 ─ ReLU ─ dense 6 (linear)
      ─ label_offset + label_scale · out  →  (B, 6) float32: (x, y, z) m, (roll, pitch, yaw) rad,
                                              GCP in the camera frame, R = Rz(yaw)·Ry(pitch)·Rx(roll)

The layer order (pool before LRN in the first block, LRN before pool in the second) and 'SAME'
padding are TensorFlow's CIFAR-10 model, which the paper's architecture is; with 'SAME' the
`paper` configuration has 61,619,590 parameters (the paper: "approximately 61.5 million"), 61.4 M of
them in the first dense layer (50·50·64·384). Parameters are float32; `ModelConfig.dtype` sets the
compute dtype (bfloat16 on GPUs); LRN and the output are computed in float32.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from graspbench.model.config import Config, ModelConfig
from graspbench.model.hypotheses import head_output


# ---------------------------------------------------------------------- max-pool
def _pool_geometry(n: int, window: int, stride: int, padding: str) -> tuple[int, tuple[int, int]]:
    """Output size and (low, high) padding of one spatial axis (TF/XLA 'SAME' and 'VALID' rules)."""
    if padding == "SAME":
        out = -(-n // stride)
        total = max((out - 1) * stride + window - n, 0)
        return out, (total // 2, total - total // 2)
    return (n - window) // stride + 1, (0, 0)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3))
def max_pool(x: jax.Array, window: int, stride: int, padding: str) -> jax.Array:
    """Max-pool `x: (B, H, W, C)` with a window×window window and stride (padding with −inf).

    Same values and gradient as `flax.linen.max_pool` (the gradient goes to the first maximum of each
    window in row-major order, like XLA's select-and-scatter). Its custom backward pass saves only the
    input and works at the output resolution (see `_max_pool_bwd`); JAX's default rule, on CPU,
    materialises four int32 index tensors of the padded input size — 41 MB per 200×200×64 image, the
    largest part of the paper network's training memory.
    """
    # Separable: rows, then columns (the max over a rectangle is the max of the row maxima; 'SAME'
    # padding is per axis). 4× faster on CPU than one 3×3 reduce_window, same values.
    init = jnp.array(-jnp.inf, x.dtype)
    x = lax.reduce_window(x, init, lax.max, (1, window, 1, 1), (1, stride, 1, 1), padding)
    return lax.reduce_window(x, init, lax.max, (1, 1, window, 1), (1, 1, stride, 1), padding)


def _max_pool_fwd(x, window, stride, padding):
    return max_pool(x, window, stride, padding), x


def _max_pool_bwd(window, stride, padding, x, g):
    # Each output gradient goes to the first maximum of its window (row-major), like XLA's
    # SelectAndScatter — which XLA:CPU expands into int32 index tensors and a scatter. Here instead:
    # (1) the argmax offset per output as int8, at the output resolution; (2) the input gradient one
    # stride phase at a time — input row p = stride·t + a only receives from window offsets
    # i ≡ a (mod stride), i.e. from outputs t − k with i = a + stride·k — so every term is an
    # output-sized tensor shifted by k; (3) the phases interleaved into the input's shape.
    B, H, W, C = x.shape
    s, w = stride, window
    oh, ph = _pool_geometry(H, w, s, padding)
    ow, pw = _pool_geometry(W, w, s, padding)
    xp = jnp.pad(x, ((0, 0), ph, pw, (0, 0)), constant_values=-jnp.inf)
    T, U = -(-xp.shape[1] // s), -(-xp.shape[2] // s)
    win = [lax.slice(xp, (0, i, j, 0), (B, i + s * (oh - 1) + 1, j + s * (ow - 1) + 1, C), (1, s, s, 1))
           for i in range(w) for j in range(w)]
    y = functools.reduce(jnp.maximum, win)
    first = jnp.full(y.shape, w * w - 1, jnp.int8)
    for n in range(w * w - 2, -1, -1):
        first = jnp.where(win[n] == y, jnp.int8(n), first)
    zero = jnp.zeros((), g.dtype)
    phases = []
    for a in range(s):
        row = []
        for b in range(s):
            acc = jnp.zeros((B, T, U, C), g.dtype)
            for k in range((w - a + s - 1) // s):
                for l in range((w - b + s - 1) // s):
                    n = (a + s * k) * w + (b + s * l)
                    term = jnp.where(first == n, g, zero)  # (B, oh, ow, C), lands at t = o + k
                    acc = acc + lax.pad(term, zero, ((0, 0, 0), (k, T - oh - k, 0), (l, U - ow - l, 0), (0, 0, 0)))
            row.append(acc)
        phases.append(jnp.stack(row, axis=3))  # (B, T, U, s, C)
    gp = jnp.stack(phases, axis=2).reshape(B, T * s, U * s, C)  # (B, T, s, U, s, C) → interleaved
    return (gp[:, ph[0]:ph[0] + H, pw[0]:pw[0] + W, :],)


max_pool.defvjp(_max_pool_fwd, _max_pool_bwd)


# ---------------------------------------------------------------------- local response normalisation
def _band(c: int, radius: int) -> jax.Array:
    idx = np.arange(c)
    return jnp.asarray((np.abs(idx[:, None] - idx[None, :]) <= radius).astype(np.float32))


def _lrn_base(x, radius, bias, alpha):
    # The window sum Σ_{|k−c|≤r} x_k² as a product with a banded (C, C) 0/1 matrix: one small matmul,
    # faster in XLA than a reduce_window along the channel axis.
    return bias + alpha * jnp.dot(jnp.square(x), _band(x.shape[-1], radius), precision=lax.Precision.HIGHEST)


def _pow_neg(base, beta):
    if beta == 0.75:  # base^−0.75 = base^−0.5 · base^−0.25: rsqrt and sqrt instead of log and exp
        r = lax.rsqrt(base)
        return r * jnp.sqrt(r)
    return jnp.power(base, -beta)


@functools.partial(jax.custom_vjp, nondiff_argnums=(1, 2, 3, 4))
def _lrn(x, radius, bias, alpha, beta):
    return x * _pow_neg(_lrn_base(x, radius, bias, alpha), beta)


def _lrn_fwd(x, radius, bias, alpha, beta):
    return _lrn(x, radius, bias, alpha, beta), x


def _lrn_bwd(radius, bias, alpha, beta, x, g):
    # out_c = x_c · base_c^−β, base_c = bias + α Σ_{|k−c|≤r} x_k²  ⇒
    # ∂L/∂x_k = g_k base_k^−β − 2αβ x_k Σ_{|c−k|≤r} g_c x_c base_c^−β−1 (the band is symmetric).
    base = _lrn_base(x, radius, bias, alpha)
    s = _pow_neg(base, beta)
    t = g * x * s / base
    return (g * s - 2.0 * alpha * beta * x * jnp.dot(t, _band(x.shape[-1], radius), precision=lax.Precision.HIGHEST),)


_lrn.defvjp(_lrn_fwd, _lrn_bwd)


def lrn(x: jax.Array, radius: int = 4, bias: float = 1.0, alpha: float = 0.001 / 9.0, beta: float = 0.75) -> jax.Array:
    """Local response normalisation with `tf.nn.local_response_normalization` semantics.

    `x: (..., C)`; for each channel c, sqr_sum = Σ_{k=c−r}^{c+r} x[..., k]² (channels outside [0, C)
    are absent) and out = x / (bias + alpha · sqr_sum)^beta. Note: alpha is not divided by the window
    size (TF's convention, unlike Caffe's). Computed in float32 (cast back to x's dtype); the custom
    backward pass saves only x (the default one saves three more tensors of x's size).
    """
    dtype = x.dtype
    return _lrn(x.astype(jnp.float32), int(radius), float(bias), float(alpha), float(beta)).astype(dtype)


class ConvBlock(nn.Module):
    """conv k×k → ReLU → (max-pool → LRN | LRN → max-pool). `x: (B, H, W, C_in)` → `(B, H', W', features)`."""

    features: int
    cfg: ModelConfig
    pool_first: bool
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        m = self.cfg
        x = nn.Conv(self.features, (m.kernel_size, m.kernel_size), strides=(1, 1), padding=m.padding,
                    dtype=self.dtype, param_dtype=jnp.float32, name="conv")(x)
        pool = lambda y: max_pool(y, m.pool_window, m.pool_stride, m.padding)
        norm = lambda y: lrn(y, m.lrn_radius, m.lrn_bias, m.lrn_alpha, m.lrn_beta)
        if self.pool_first:
            # conv → ReLU → pool → LRN, computed as conv → pool → ReLU → LRN: max-pooling commutes with
            # the (monotone) ReLU, and this way the full-resolution tensor is stored once, not twice.
            return norm(nn.relu(pool(x)))
        return pool(norm(nn.relu(x)))


class DenseOutIn(nn.Module):
    """A dense layer whose kernel is stored transposed, `(features, in)`: for one image at a time,
    XLA:CPU's matrix-vector product reads the paper's 246 MB first-layer kernel about twice as fast
    in this layout (measured: 16 ms against 38 ms). Only inference uses it (`DCNN(single_image=True)`,
    parameters converted by `to_single_image_params`); training keeps flax's `(in, features)`."""

    features: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x):
        kernel = self.param("kernel", nn.initializers.lecun_normal(), (self.features, x.shape[-1]), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
        y = lax.dot_general(x.astype(self.dtype), kernel.astype(self.dtype), (((1,), (1,)), ((), ())))
        return y + bias.astype(self.dtype)


class DCNN(nn.Module):
    """depth `(B, H, W, 1) float32, m, along the optical axis` (H, W = the config's input size; 0 =
    background) → `(B, 6) float32` (x, y, z m; roll, pitch, yaw rad), GCP pose in the camera frame;
    with `head = "multi"` → `(B, K, 10) float32` hypotheses (graspbench.model.hypotheses).

    single_image: the first dense kernel is stored transposed (`DenseOutIn`), faster for B = 1."""

    cfg: ModelConfig
    single_image: bool = False

    @nn.compact
    def __call__(self, depth):
        m = self.cfg
        dtype = jnp.dtype(m.dtype)
        x = (depth.astype(jnp.float32) - m.input_offset) * m.input_scale
        if m.downsample > 1:
            x = nn.avg_pool(x, (m.downsample, m.downsample), (m.downsample, m.downsample))
        x = x.astype(dtype)
        block = nn.remat(ConvBlock) if m.remat else ConvBlock
        for i, f in enumerate(m.conv_features):
            x = block(f, m, pool_first=(i == 0), dtype=dtype, name=f"block{i + 1}")(x)
        x = x.reshape((x.shape[0], -1))
        for i, f in enumerate(m.dense_features):
            if i == 0 and self.single_image:
                dense = DenseOutIn(f, dtype=dtype, name="dense1")
            else:
                dense = nn.Dense(f, dtype=dtype, param_dtype=jnp.float32, name=f"dense{i + 1}")
            x = nn.relu(dense(x))
        if m.head == "multi":  # (B, K, 10): pose, 6-D rotation and confidence per hypothesis
            raw = nn.Dense(m.hypotheses * 10, dtype=jnp.float32, param_dtype=jnp.float32, name="out")(x.astype(jnp.float32))
            return head_output(raw, m)
        out = nn.Dense(6, dtype=jnp.float32, param_dtype=jnp.float32, name="out")(x.astype(jnp.float32))
        return jnp.asarray(m.label_offset, jnp.float32) + jnp.asarray(m.label_scale, jnp.float32) * out


def build_model(cfg: Config | ModelConfig) -> DCNN:
    return DCNN(cfg.model if isinstance(cfg, Config) else cfg)


def init_params(cfg: Config | ModelConfig, rng: jax.Array):
    """Fresh parameters (a pytree of float32 arrays) for `cfg`, initialised from `rng`."""
    mc = cfg.model if isinstance(cfg, Config) else cfg
    dummy = jnp.zeros((1, mc.input_height, mc.input_width, 1), jnp.float32)
    return build_model(mc).init(rng, dummy)["params"]


def param_shapes(cfg: Config | ModelConfig):
    """The parameter pytree as `jax.ShapeDtypeStruct`s (`jax.eval_shape`: nothing is allocated)."""
    return jax.eval_shape(lambda: init_params(cfg, jax.random.key(0)))


def param_count(cfg: Config | ModelConfig) -> int:
    """Number of trainable parameters of `cfg`, without allocating them."""
    return int(sum(math.prod(s.shape) for s in jax.tree_util.tree_leaves(param_shapes(cfg))))


def to_single_image_params(params):
    """Parameters of `DCNN(cfg)` → those of `DCNN(cfg, single_image=True)` (dense1 kernel transposed,
    a copy; the other leaves are shared)."""
    out = dict(params)
    out["dense1"] = dict(params["dense1"], kernel=jnp.asarray(params["dense1"]["kernel"]).T.copy())
    return out
