"""Contact wrenches of a grasp: linearised Coulomb friction cones mapped to 6-D wrench space.

Conventions (DESIGN.md): SI units, object frame, contact normals point *into* the object (the
direction the finger pushes). A wrench row is ``[f, torque_scale * (p - torque_reference) x f]``:
force first, then the scaled torque, so force and torque blocks are commensurable (both
dimensionless when ``torque_scale`` is one over a length of the object).

Tangent basis. Each cone is built in a frame ``(t1, t2, n)`` given by the *shortest-arc rotation*
that takes +z to ``n`` (``t1 = R e_x``, ``t2 = R e_y``; the same construction Simox uses for its
cones, so both variants put their edges at the same azimuths for a given outward/inward frame).
It is deterministic and smooth everywhere except at ``n = -z`` itself: by the hairy-ball theorem
every tangent field on the sphere has a singular point somewhere, and one point is the fewest. In
a cap of half-angle ~1.4 mrad around ``-z`` (``1 + n_z < 1e-6``) the basis is ``t1 = e_x``
projected onto the tangent plane, ``t2 = n x t1``. A rotated basis only rotates the cone polygon
about its axis, which changes epsilon by at most the linearisation error and force closure only
at the boundary.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = [
    "tangent_basis",
    "cone_edges_local",
    "contact_wrenches",
    "contact_wrenches_batch",
    "pad_contacts",
    "soft_torsion",
    "rows_per_contact",
]

_CAP = 1e-6  # 1 + n_z below this: inside the cap around -z where the shortest-arc basis is ill-conditioned


def _as_unit(normals: np.ndarray, name: str = "normals") -> np.ndarray:
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape[-1:] != (3,):
        raise ValueError(f"{name}: expected shape (..., 3), got {normals.shape}")
    if not np.all(np.isfinite(normals)):
        raise ValueError(f"{name}: contains NaN or inf")
    norm = np.linalg.norm(normals, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError(f"{name}: contains a zero-length normal; a contact needs a direction")
    return normals / norm


def tangent_basis(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic orthonormal tangents ``(t1, t2)`` with ``t1 x t2 = n`` (right-handed).

    normals: (..., 3) float64, unit (re-normalised here), any frame.
    Returns t1, t2: (..., 3) float64, same frame. See the module docstring for the construction.
    """
    n = _as_unit(normals)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    onepz = 1.0 + z
    cap = onepz < _CAP
    a = 1.0 / np.where(cap, 1.0, onepz)
    t1 = np.stack([1.0 - a * x * x, -a * x * y, -x], axis=-1)
    # Inside the cap: e_x projected onto the tangent plane (n is within 1.4 mrad of -z, so e_x is
    # nearly tangent and the projection is well conditioned).
    ex = np.zeros_like(n)
    ex[..., 0] = 1.0
    t1 = np.where(cap[..., None], ex, t1)
    # One Gram-Schmidt step removes the rounding of the closed form near the cap.
    t1 = t1 - np.sum(t1 * n, axis=-1, keepdims=True) * n
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    return t1, t2


def cone_edges_local(cone_edges: int) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the edge azimuths theta_j = 2 pi j / cone_edges: two (cone_edges,) float64 arrays."""
    if int(cone_edges) != cone_edges or cone_edges < 3:
        raise ValueError(f"cone_edges must be an integer >= 3 (a cone needs a polygon), got {cone_edges}")
    theta = 2.0 * np.pi * np.arange(int(cone_edges)) / int(cone_edges)
    return np.cos(theta), np.sin(theta)


def soft_torsion(mu: float, patch_radius: float) -> float:
    """The torsional friction coefficient gamma (m) of a soft contact: the largest torque about the
    normal per unit normal force, ``|tau_n| <= gamma f_n``. For a flat circular patch of radius
    ``patch_radius`` (m) with uniform pressure and Coulomb friction ``mu`` the limit is
    ``gamma = (2/3) mu patch_radius`` (integral of mu p r dA over the disc; Howe & Cutkosky 1996)."""
    if not (math.isfinite(mu) and mu >= 0.0 and math.isfinite(patch_radius) and patch_radius >= 0.0):
        raise ValueError(f"mu and patch_radius must be finite and >= 0, got {mu}, {patch_radius}")
    return 2.0 / 3.0 * float(mu) * float(patch_radius)


def rows_per_contact(cone_edges: int, torsion: float = 0.0) -> int:
    """Wrench rows one contact contributes: the cone's edges, plus 2 torsion generators when soft."""
    return int(cone_edges) + (2 if torsion > 0.0 else 0)


def contact_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float | np.ndarray,
    cone_edges: int = 8,
    torque_reference: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    torque_scale: float | np.ndarray = 1.0,
    torsion: float = 0.0,
) -> np.ndarray:
    """Primitive wrenches of point contacts with Coulomb friction (Ferrari-Canny "L1" grasp), or of
    soft-finger contacts (``torsion > 0``).

    Each contact contributes ``cone_edges`` edge forces with unit normal component,
    ``f_j = n + mu (cos theta_j t1 + sin theta_j t2)``, ``theta_j = 2 pi j / cone_edges``, so the
    polygon is *inscribed* in the true cone (the linearised cone is never more generous than
    Coulomb). The grasp wrench space is the convex hull of the rows.

    points: (..., n, 3) float64, m, object frame — contact positions.
    normals: (..., n, 3) float64, unit, object frame — pointing INTO the object (push direction).
    mu: float >= 0, or (...,) float64 per batch item — Coulomb friction coefficient (tan of the
        cone half-angle).
    cone_edges: int >= 3 — edges of the polygonal cone.
    torque_reference: (3,) or (..., 3) float64, m, object frame — the point torques are taken about
        (object centre or centre of mass).
    torque_scale: float or (...,) float64, 1/m — multiplies the torque block (e.g. 1 / object radius).
    torsion: float >= 0, m — the soft-finger torsional friction coefficient gamma (`soft_torsion`);
        0 is the hard point contact. A soft contact can also push a torque about its normal,
        ``|tau_n| <= gamma f_n``; its friction set ``(f_t / mu)^2 + (tau_n / gamma)^2 <= f_n^2`` (the
        elliptic limit surface used by GraspIt!'s and Dex-Net's soft fingers) is linearised by the
        cone's edges (torsion 0) plus two generators ``f = n, tau_n = +-gamma``, all on the
        ellipsoid's boundary, so the linearisation is inscribed (never more generous than the model).

    Returns (..., n * r, 6) float64 with r = `rows_per_contact(cone_edges, torsion)`: rows
    ``[f, torque_scale ((p - ref) x f + tau_n n)]``, contact-major (rows ``i*r : (i+1)*r`` belong to
    contact ``i``: the cone edges, then the two torsion generators). Leading batch dimensions are
    broadcast; use `pad_contacts` + `contact_wrenches_batch` for ragged grasps.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (3,) or p.ndim < 2:
        raise ValueError(f"points: expected shape (..., n, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points: contains NaN or inf")
    n = _as_unit(normals)
    if n.shape != p.shape:
        raise ValueError(f"normals: shape {n.shape} does not match points {p.shape}")
    mu = np.asarray(mu, dtype=np.float64)
    if not np.all(np.isfinite(mu)) or np.any(mu < 0):
        raise ValueError(f"mu must be finite and >= 0, got {mu}")
    ref = np.asarray(torque_reference, dtype=np.float64)
    scale = np.asarray(torque_scale, dtype=np.float64)
    batch = p.shape[:-2]
    for name, arr, tail in (("mu", mu, ()), ("torque_scale", scale, ()), ("torque_reference", ref, (3,))):
        if arr.shape not in (tail, batch + tail):
            raise ValueError(f"{name}: expected shape {tail} or {batch + tail} (one per grasp), got {arr.shape}")
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(scale))):
        raise ValueError("torque_reference / torque_scale: contains NaN or inf")
    cos, sin = cone_edges_local(cone_edges)
    t1, t2 = tangent_basis(n)
    mu_b = mu[..., None, None, None]  # (..., 1, 1, 1) against (..., n, k, 3)
    f = n[..., :, None, :] + mu_b * (cos[:, None] * t1[..., :, None, :] + sin[:, None] * t2[..., :, None, :])
    r = p - ref[..., None, :]
    tau = np.cross(r[..., :, None, :], f) * scale[..., None, None, None]
    w = np.concatenate([f, tau], axis=-1)
    if not (math.isfinite(torsion) and torsion >= 0.0):
        raise ValueError(f"torsion must be finite and >= 0, got {torsion}")
    if torsion > 0.0:
        rn = np.cross(r, n)[..., :, None, :]  # (..., n, 1, 3): moment of the pure normal force
        sgn = np.array([1.0, -1.0])[:, None]  # (2, 1)
        tau_s = (rn + sgn * float(torsion) * n[..., :, None, :]) * scale[..., None, None, None]
        f_s = np.broadcast_to(n[..., :, None, :], tau_s.shape)
        w = np.concatenate([w, np.concatenate([f_s, tau_s], axis=-1)], axis=-2)
    return w.reshape(*w.shape[:-3], w.shape[-3] * w.shape[-2], 6)


def pad_contacts(
    points: Sequence[np.ndarray], normals: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stack ragged per-grasp contact lists into padded arrays.

    points, normals: sequences of B arrays, item b (n_b, 3) float64 (m / unit, object frame).
    Returns points (B, n_max, 3), normals (B, n_max, 3) (padding rows: point 0, normal +z) and
    mask (B, n_max) bool, True for real contacts.
    """
    if len(points) != len(normals):
        raise ValueError(f"{len(points)} point arrays but {len(normals)} normal arrays")
    counts = [np.asarray(p).reshape(-1, 3).shape[0] for p in points]
    B, n_max = len(points), max(counts, default=0)
    P = np.zeros((B, n_max, 3))
    N = np.zeros((B, n_max, 3))
    N[..., 2] = 1.0
    mask = np.zeros((B, n_max), dtype=bool)
    for b, (p, nn, c) in enumerate(zip(points, normals, counts)):
        nn = np.asarray(nn, dtype=np.float64).reshape(-1, 3)
        if nn.shape[0] != c:
            raise ValueError(f"grasp {b}: {c} points but {nn.shape[0]} normals")
        P[b, :c] = np.asarray(p, dtype=np.float64).reshape(-1, 3)
        N[b, :c] = nn
        mask[b, :c] = True
    return P, N, mask


def contact_wrenches_batch(
    points: np.ndarray,
    normals: np.ndarray,
    mu: float | np.ndarray,
    mask: np.ndarray | None = None,
    cone_edges: int = 8,
    torque_reference: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    torque_scale: float | np.ndarray = 1.0,
    torsion: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Wrenches of B grasps at once, padded.

    points, normals: (B, n, 3) float64 (m / unit inward, object frame), e.g. from `pad_contacts`.
    mu: float or (B,) float64. mask: (B, n) bool or None (all real). torque_reference: (3,) or
    (B, 3) float64, m. torque_scale: float or (B,) float64, 1/m. torsion: m, soft-finger gamma
    (0: hard contacts; see `contact_wrenches`).

    Returns W (B, n * r, 6) float64 (r = `rows_per_contact`) with the rows of padded contacts set to zero, and
    wmask (B, n * r) bool. Zero rows are harmless to `is_force_closure_batch` (a zero
    wrench does not change the positive span), and `epsilon_quality_batch` drops them.
    """
    W = contact_wrenches(points, normals, mu, cone_edges, torque_reference, torque_scale, torsion)
    r = rows_per_contact(cone_edges, torsion)
    if W.ndim != 3:
        raise ValueError(f"points: expected shape (B, n, 3), got {np.shape(points)}")
    if mask is None:
        wmask = np.ones(W.shape[:2], dtype=bool)
    else:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != W.shape[:1] + (W.shape[1] // r,):
            raise ValueError(f"mask: expected shape {W.shape[0], W.shape[1] // r}, got {mask.shape}")
        wmask = np.repeat(mask, r, axis=1)
        W = np.where(wmask[..., None], W, 0.0)
    return W, wmask
