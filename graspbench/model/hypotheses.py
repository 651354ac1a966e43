"""The multi-hypothesis head (`ModelConfig.head = "multi"`): K grasp poses per image, each with a
confidence, trained against a set of M acceptable grasps per image. Pure JAX functions.

Why: the paper's label (the database grasp nearest the comfortable pose Φ) is multimodal — in about
half the views another grasp more than 50 mm or 45° away is almost as near Φ, and a 5° turn of the
object flips the label between them (DESIGN.md, December 18). One regression averages such modes into
a pose between two grasps, which is no grasp at all. Here each view's label is its M database grasps
nearest Φ (`graspbench.model.targets`), the network proposes K hypotheses, and only the hypothesis
nearest an acceptable grasp is pulled to it (winner-takes-all, Guzman-Rivera et al. 2012; relaxed as in
Rupprecht et al. 2017 so that no hypothesis starves); a confidence per hypothesis learns which one wins.

Network output per image `(K, 10) float32`: (x, y, z) m of the GCP in the camera frame, a 6-D rotation
(the first two columns of R before Gram–Schmidt, Zhou et al. 2019: continuous, unlike roll-pitch-yaw),
and a confidence logit. Labels per image `(M · 12,) float32`: for each target (x, y, z) m, then R
row-major, camera frame.

Distance between a hypothesis and a target (dimensionless, the paper's normalisers):
    d = ‖p_k − p_m‖ / θ + angle(R_kᵀ R_m) / ω,      θ = 0.02 m, ω = π/16 (LossConfig)
Per image: d_k = min_m d(k, m) (the target hypothesis k is nearest), winner w = argmin_k d_k,
    loss = (1 − ε) d_w + ε/(K − 1) Σ_{k≠w} d_k + λ · CE(softmax(logits), w)
averaged over the batch (`weights` for padded batches). Not squared: a sum of distances, so one far
hypothesis cannot dominate. Metrics: position and rotation error of the *selected* hypothesis (highest
confidence) against the target nearest it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from graspbench.model.config import LossConfig, ModelConfig
from graspbench.model.loss import LossTerms, safe_norm


class Hypotheses(NamedTuple):
    """pos `(..., K, 3)` m; rot `(..., K, 3, 3)`; logits `(..., K)`; camera frame."""

    pos: jax.Array
    rot: jax.Array
    logits: jax.Array


def sixd_to_matrix(a: jax.Array) -> jax.Array:
    """`(..., 6)` (two 3-vectors a1, a2) → `(..., 3, 3)` rotation with columns b1, b2, b3:
    b1 = a1/‖a1‖, b2 = normalise(a2 − (b1·a2) b1), b3 = b1 × b2 (Zhou et al. 2019)."""
    a1, a2 = a[..., 0:3], a[..., 3:6]
    b1 = a1 / jnp.maximum(safe_norm(a1)[..., None], 1e-8)
    u2 = a2 - jnp.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = u2 / jnp.maximum(safe_norm(u2)[..., None], 1e-8)
    b3 = jnp.cross(b1, b2)
    return jnp.stack([b1, b2, b3], axis=-1)


def matrix_to_sixd(R) -> np.ndarray:
    """`(..., 3, 3)` → `(..., 6)`: the first two columns (the inverse of `sixd_to_matrix` on rotations)."""
    R = np.asarray(R)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def split(out: jax.Array) -> Hypotheses:
    """Network output `(..., K, 10)` → Hypotheses."""
    return Hypotheses(out[..., 0:3], sixd_to_matrix(out[..., 3:9]), out[..., 9])


def matrix_angle(Ra: jax.Array, Rb: jax.Array) -> jax.Array:
    """Angle (rad, [0, π]) of Raᵀ Rb for broadcastable `(..., 3, 3)`: atan2(‖vee(M − Mᵀ)‖/2, (tr M − 1)/2)."""
    M = jnp.einsum("...ji,...jk->...ik", Ra, Rb)
    vee = jnp.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], axis=-1)
    return jnp.arctan2(0.5 * safe_norm(vee), 0.5 * (M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1.0))


def unpack_targets(label: jax.Array, targets: int) -> tuple[jax.Array, jax.Array]:
    """Label `(B, M · 12)` → positions `(B, M, 3)` m and rotations `(B, M, 3, 3)`."""
    t = label.reshape(label.shape[0], targets, 12)
    return t[..., :3], t[..., 3:].reshape(label.shape[0], targets, 3, 3)


def pack_targets(poses) -> np.ndarray:
    """`(N, M, 4, 4)` poses → `(N, M · 12) float32` labels (the inverse of `unpack_targets`)."""
    P = np.asarray(poses, dtype=np.float64)
    return np.concatenate([P[..., :3, 3], P[..., :3, :3].reshape(*P.shape[:-2], 9)], axis=-1).reshape(len(P), -1).astype(np.float32)


def distances(h: Hypotheses, tpos: jax.Array, trot: jax.Array, cfg: LossConfig) -> tuple[jax.Array, jax.Array, jax.Array]:
    """`(B, K, M)` position error (m), rotation error (rad) and combined distance d of every
    hypothesis–target pair."""
    pe = safe_norm(h.pos[:, :, None, :] - tpos[:, None, :, :])
    re = matrix_angle(h.rot[:, :, None], trot[:, None, :])
    return pe, re, pe / cfg.theta + re / cfg.omega


def _wmean(x, weights):
    if weights is None:
        return jnp.mean(x)
    w = weights.astype(jnp.float32)
    return jnp.sum(w * x) / jnp.maximum(jnp.sum(w), 1e-12)


def selected_errors(out: jax.Array, label: jax.Array, cfg: LossConfig) -> tuple[jax.Array, jax.Array]:
    """`(B,)` position error (m) and rotation error (rad) of the most confident hypothesis against the
    target nearest it (in d)."""
    h = split(out.astype(jnp.float32))
    tpos, trot = unpack_targets(label.astype(jnp.float32), cfg.targets)
    pe, re, d = distances(h, tpos, trot, cfg)
    b = jnp.arange(out.shape[0])
    k = jnp.argmax(h.logits, axis=-1)
    m = jnp.argmin(d[b, k], axis=-1)
    return pe[b, k, m], re[b, k, m]


def multi_loss_terms(out: jax.Array, label: jax.Array, cfg: LossConfig, weights: jax.Array | None = None) -> LossTerms:
    """`out: (B, K, 10)`, `label: (B, M · 12)` → LossTerms (dpos, drot: the winners' mean normalised
    position and rotation terms; pos_err_mm, rot_err_deg: the selected hypothesis's errors)."""
    out = out.astype(jnp.float32)
    h = split(out)
    tpos, trot = unpack_targets(label.astype(jnp.float32), cfg.targets)
    pe, re, d = distances(h, tpos, trot, cfg)
    K = out.shape[1]
    nearest = jnp.argmin(d, axis=-1)                                   # (B, K) target nearest each hypothesis
    dk = jnp.min(d, axis=-1)                                           # (B, K)
    win = jax.lax.stop_gradient(jnp.argmin(dk, axis=-1))               # (B,)
    onehot = jax.nn.one_hot(win, K)
    eps = cfg.wta_epsilon if K > 1 else 0.0
    wk = (1.0 - eps) * onehot + (eps / max(K - 1, 1)) * (1.0 - onehot)
    per_image = jnp.sum(wk * dk, axis=-1)
    ce = -jnp.sum(onehot * jax.nn.log_softmax(h.logits, axis=-1), axis=-1)
    b = jnp.arange(out.shape[0])
    pw = pe[b, win, nearest[b, win]]
    rw = re[b, win, nearest[b, win]]
    loss = _wmean(per_image, weights) + cfg.confidence_weight * _wmean(ce, weights)
    ps, rs = selected_errors(out, label, cfg)
    return LossTerms(loss=loss, dpos=_wmean(pw, weights) / cfg.theta, drot=_wmean(rw, weights) / cfg.omega,
                     pos_err_mm=1000.0 * _wmean(jax.lax.stop_gradient(ps), weights),
                     rot_err_deg=jnp.degrees(_wmean(jax.lax.stop_gradient(rs), weights)))


def head_output(raw: jax.Array, m: ModelConfig) -> jax.Array:
    """The last dense layer's `(B, K · 10)` → `(B, K, 10)`: positions label_offset[:3] + label_scale[:3] ·
    raw, the 6-D rotation as the reference rotation's (label_offset[3:], rpy) plus raw, logits raw."""
    from graspbench.transforms import rpy_to_matrix

    raw = raw.reshape(raw.shape[0], m.hypotheses, 10)
    ref = jnp.asarray(matrix_to_sixd(rpy_to_matrix(m.label_offset[3:])), jnp.float32)
    pos = jnp.asarray(m.label_offset[:3], jnp.float32) + jnp.asarray(m.label_scale[:3], jnp.float32) * raw[..., :3]
    return jnp.concatenate([pos, ref + raw[..., 3:9], raw[..., 9:10]], axis=-1)


def to_poses(out) -> tuple[np.ndarray, np.ndarray]:
    """Network output `(B, K, 10)` → poses `(B, K, 4, 4) float64` T_cam_gcp and confidences `(B, K)`
    (softmax of the logits), in numpy."""
    o = np.asarray(out, dtype=np.float64)
    a1, a2 = o[..., 3:6], o[..., 6:9]
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), 1e-8)
    u2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = u2 / np.maximum(np.linalg.norm(u2, axis=-1, keepdims=True), 1e-8)
    R = np.stack([b1, b2, np.cross(b1, b2)], axis=-1)
    T = np.zeros(o.shape[:-1] + (4, 4))
    T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = R, o[..., :3], 1.0
    z = o[..., 9] - o[..., 9].max(axis=-1, keepdims=True)
    conf = np.exp(z) / np.exp(z).sum(axis=-1, keepdims=True)
    return T, conf


__all__ = ["Hypotheses", "distances", "head_output", "matrix_angle", "matrix_to_sixd", "multi_loss_terms",
           "pack_targets", "selected_errors", "sixd_to_matrix", "split", "to_poses", "unpack_targets"]

