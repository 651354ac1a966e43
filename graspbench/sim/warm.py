"""Cross-copy warm start of the closing engine: the displaced copies of one grasp replay the nominal
closing's certified prefix instead of recomputing it.

`evaluate_robustness` closes the hand at N small rigid displacements of one nominal pose, from the
same start joints. While a copy's check answers equal the nominal's, the copy steps through
bitwise-identical joint values, so its state at the start of an iteration equals the nominal's. A
check answer transfers when it is *certified* for the copy:

- hand-hand pairs (finger against finger or palm) are moved rigidly with the whole hand: their
  distances are the nominal's; an answer transfers where it was decided beyond ±`CLEAR` (not by the
  collider within rounding of contact);
- a hand-object pair's distance at the same joints differs from the nominal's by at most how far
  the copy's displacement `D = W_copy · W_nominal⁻¹` (world frame) moves the hand geom's points: for a
  point `x`, `|D x − x| ≤ a + b·|x − c|` with `a = |D c − c|` (m) and `b = ‖R_D − I‖₂ = 2 sin(θ/2)`
  for any centre `c` (here the nominal GCP). So a lower bound `lb` on the nominal's distance with
  reach `ρ ≥ max |x − c|` over the geom's points certifies the copy clear where
  `lb − CLEAR > a + b·ρ`, and an upper bound `ub` (penetrating) certifies it penetrating where
  `−ub − CLEAR > a + b·ρ`.

The nominal is closed once in *record* mode (`close_batch(wmode=1)`): its object pairs are accepted
by a bound only with the slack the worst copy needs (else they get the exact answer), no window
skips an object pair, and per iteration it stores the state at the iteration's start and, for a grid
of rotation norms `B_k`, the least `slack − B_k·ρ` over its object-pair answers (−inf where a hand-hand
answer was within rounding of contact). A copy with `(a, b)`, `B_k ≥ b`, replays every iteration whose
entry exceeds `a`; it starts (`wmode=2`) at the stored start of the first one that does not
(`resume_ticks`), or at the stored final state where none fails, and from there runs the exact
kernel. Its answers are the reference's: the replayed iterations are certified, the rest is the
kernel as always (its per-pair caches start empty, which is always valid).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

KB = 8  # rotation-norm grid of the record table
CHECK_CAP = 200_000  # checks recorded per nominal closing (later ones are not reused)
MIN_SAVED = 0.30  # warm calls whose copies saved on average less than this share of the nominal's steps
SAVED_WINDOW = 3  # ... over the engine's last this many warm calls do not pay:
BACKOFF = 16  # ... its next calls this many close plainly (a speed policy: the answers are the same)
_REL, _ABS = 1e-9, 1e-9  # the copies' displacement bounds are enlarged by this (relative, m)


class WarmRecord(NamedTuple):
    """The record of one nominal closing (filled by the kernel in record mode).

    wcen: (3,) m, world — the displacement centre; wab: (2,) [a (m), b] of the worst copy;
    wB: (KB,) rotation-norm grid; wrv: (ngeom,) m, each geom's hull radius about its origin;
    wm: (T, KB) m, per iteration the least certified slack less wB·reach; wsq: (T, nq) qpos, wsj:
    (T, n_joints) rad or m, wsi: (T, 4) int64, wsd: (T, n_actors) bool, wsh: (T, n_links) bool — the
    state at each iteration's start; wfin: (5,) int64 [valid, rounds, total, ticks, checks]; wfq: (n_joints,),
    wfqp: (nq,), wfh: (n_links,) bool — the final state. Per check (iteration, joint): ck_idx (T, n_joints)
    int64 its row or -1; ck_q (Nc, n_joints) the tentative joints; ck_hit (Nc,) bool the answer;
    ck_links (Nc, n_links) bool the links its object pairs hit; ck_m (Nc, KB) m its least slack as wm.
    act_rel_ptr (n_actors + 1,), act_rel: per actor the joints that move its pairs (`actor_joints`)."""

    wcen: np.ndarray
    wab: np.ndarray
    wB: np.ndarray
    wrv: np.ndarray
    wm: np.ndarray
    wsq: np.ndarray
    wsj: np.ndarray
    wsi: np.ndarray
    wsd: np.ndarray
    wsh: np.ndarray
    wfin: np.ndarray
    wfq: np.ndarray
    wfqp: np.ndarray
    wfh: np.ndarray
    ck_idx: np.ndarray
    ck_q: np.ndarray
    ck_hit: np.ndarray
    ck_links: np.ndarray
    ck_m: np.ndarray
    act_rel_ptr: np.ndarray
    act_rel: np.ndarray


def actor_joints(engine) -> tuple[np.ndarray, np.ndarray]:
    """Per actor, the joints whose values its check's answer depends on: those that move a geom of one
    of its pairs (`pair_kidx`; the root pose aside). Flattened: (ptr (n_actors + 1,), joints)."""
    cached = getattr(engine, "_warm_actor_joints", None)
    if cached is None:
        ptr, flat = [0], []
        for a0, a1 in engine.actor_pairs:
            js = sorted({int(k) for k in engine.pair_kidx[a0:a1].ravel() if k >= 0})
            flat += js
            ptr.append(len(flat))
        cached = (np.array(ptr, np.int64), np.array(flat, np.int64))
        engine._warm_actor_joints = cached
    return cached


@njit(cache=True)
def _rot(q, o, R):
    """Quaternion q[o:o+4] (wxyz, any norm) → rotation R (3, 3); returns the unit quaternion's parts."""
    nq = math.sqrt(q[o] ** 2 + q[o + 1] ** 2 + q[o + 2] ** 2 + q[o + 3] ** 2)
    w, x, y, z = q[o] / nq, q[o + 1] / nq, q[o + 2] / nq, q[o + 3] / nq
    R[0, 0], R[0, 1], R[0, 2] = w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z
    return w, x, y, z


@njit(cache=True)
def _displacements(nominal_root, roots, RD, tD, b):
    """The copies' displacements `D_i = W_i · W_nominal⁻¹` (world): rotations RD (N, 3, 3),
    translations tD (N, 3) m, and rotation norms b (N,) = ‖R_D − I‖₂ = 2 sin(θ/2) (from the relative
    quaternion's vector part). nominal_root (7,), roots (N, 7): free-joint qpos (m, wxyz)."""
    Rn = np.empty((3, 3))
    Rc = np.empty((3, 3))
    w0, x0, y0, z0 = _rot(nominal_root, 3, Rn)
    for i in range(roots.shape[0]):
        w, x, y, z = _rot(roots[i], 3, Rc)
        for r in range(3):
            for c in range(3):
                RD[i, r, c] = Rc[r, 0] * Rn[c, 0] + Rc[r, 1] * Rn[c, 1] + Rc[r, 2] * Rn[c, 2]
        for r in range(3):
            tD[i, r] = roots[i, r] - (RD[i, r, 0] * nominal_root[0] + RD[i, r, 1] * nominal_root[1]
                                      + RD[i, r, 2] * nominal_root[2])
        # vector part of q_i ⊗ conj(q_nominal): w0 v − w v0 − v × v0
        v0 = w0 * x - w * x0 - (y * z0 - z * y0)
        v1 = w0 * y - w * y0 - (z * x0 - x * z0)
        v2 = w0 * z - w * z0 - (x * y0 - y * x0)
        b[i] = 2.0 * min(math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), 1.0)


def _displacement_arrays(nominal_root, roots):
    roots = np.ascontiguousarray(roots, dtype=np.float64).reshape(-1, 7)
    N = len(roots)
    RD, tD, b = np.empty((N, 3, 3)), np.empty((N, 3)), np.empty(N)
    _displacements(np.ascontiguousarray(nominal_root, dtype=np.float64), roots, RD, tD, b)
    return RD, tD, b


def displacement_bounds(nominal_root, roots, centre) -> tuple[np.ndarray, np.ndarray]:
    """Per copy, `(a, b)` such that every point `x` of the hand moves by at most `a + b·|x − centre|`
    from the nominal closing to the copy at the same joints. nominal_root: (7,), roots: (N, 7) free-joint
    qpos (m, wxyz); centre: (3,) m world. Returns a: (N,) m (how far the centre moves), b: (N,)
    (rotation norm ‖R_D − I‖₂), both enlarged by `_REL`, `_ABS`."""
    RD, tD, b = _displacement_arrays(nominal_root, roots)
    return _bounds_about(RD, tD, b, np.asarray(centre, dtype=np.float64))


def _bounds_about(RD, tD, b, c):
    a = np.sqrt((((RD @ c) + tD - c) ** 2).sum(axis=1))
    return a * (1 + _REL) + _ABS, b * (1 + _REL) + 1e-12


def fit_centre(nominal_root, roots, fallback) -> np.ndarray:
    """`(3,)` m, world: the point that the copies' displacements move least (least squares of
    `|D_i c − c|`; `evaluate_robustness`'s copies rotate about the contact centroid), pulled weakly
    towards `fallback (3,)` (where the rotations leave it undetermined). Any centre gives valid bounds."""
    RD, tD, _ = _displacement_arrays(nominal_root, roots)
    return _fit(RD, tD, np.asarray(fallback, dtype=np.float64))


def _fit(RD, tD, fb):
    M = RD - np.eye(3)
    A = np.einsum("nji,njk->ik", M, M) + 1e-9 * np.eye(3)
    y = -np.einsum("nji,nj->i", M, tD) + 1e-9 * fb
    c = np.linalg.solve(A, y)
    return c if np.all(np.isfinite(c)) else fb.copy()


def centre_and_bounds(nominal_root, roots, fallback) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`fit_centre` and `displacement_bounds` about it, from one computation of the displacements."""
    RD, tD, b = _displacement_arrays(nominal_root, roots)
    c = _fit(RD, tD, np.asarray(fallback, dtype=np.float64))
    a, b = _bounds_about(RD, tD, b, c)
    return c, a, b


def hull_radius(geom_vert_ptr, geom_vert, geom_rbound) -> np.ndarray:
    """`(ngeom,)` m: the largest distance of a geom's hull points (geom frame) from its origin (its
    bounding-sphere radius where it has none), slightly enlarged."""
    out = np.array(geom_rbound, dtype=np.float64).copy()
    for g in range(len(out)):
        v = geom_vert[geom_vert_ptr[g]:geom_vert_ptr[g + 1]]
        if len(v):
            out[g] = float(np.sqrt((v * v).sum(axis=1)).max())
    return out * (1 + _REL) + 1e-12


def max_ticks(lo, hi, step, max_rounds: int) -> int:
    """An upper bound on a closing's iterations: joints only move forward, each iteration of a round
    but its last moves some joint, so iterations ≤ Σ_j steps across joint j's range + rounds."""
    s = 0
    for l, h, st in zip(lo, hi, step):
        if st != 0:
            s += int(math.ceil((h - l) / abs(st))) + 1
    return s + int(max_rounds) + 2


def new_record(engine, centre, a, b, max_rounds: int) -> WarmRecord:
    """The record arrays for the nominal closing of `engine` (kept on the engine and reused: call
    `release` after the copies' closing), for copies with displacement bounds `a (N,)` m, `b (N,)`
    about `centre (3,)` (m, world; `centre_and_bounds`)."""
    bmax = float(b.max()) if len(b) else 0.0
    B = bmax * (np.arange(1, KB + 1) / KB)
    B[-1] = bmax
    m = engine.scene.model
    T = max_ticks(engine.lo_raw, engine.hi_raw, engine.step, max_rounds)
    nJ, nA, nL = len(engine.lo), len(engine.actor_j), len(engine.links)
    rec = getattr(engine, "_warm_record", None)
    if rec is None or rec.wm.shape[0] != T:
        Nc = min(T * nJ, CHECK_CAP)
        ptr, rel = actor_joints(engine)
        rec = WarmRecord(
            wcen=np.zeros(3), wab=np.zeros(2), wB=np.zeros(KB),
            wrv=hull_radius(engine.geom_vert_ptr, engine.geom_vert, engine.geom_rbound),
            wm=np.full((T, KB), np.inf), wsq=np.zeros((T, m.nq)), wsj=np.zeros((T, nJ)), wsi=np.zeros((T, 4), np.int64),
            wsd=np.zeros((T, nA), np.bool_), wsh=np.zeros((T, nL), np.bool_), wfin=np.zeros(5, np.int64),
            wfq=np.zeros(nJ), wfqp=np.zeros(m.nq), wfh=np.zeros(nL, np.bool_),
            ck_idx=np.full((T, nJ), -1, np.int64), ck_q=np.zeros((Nc, nJ)), ck_hit=np.zeros(Nc, np.bool_),
            ck_links=np.zeros((Nc, nL), np.bool_), ck_m=np.full((Nc, KB), np.inf), act_rel_ptr=ptr, act_rel=rel)
        engine._warm_record = rec
    rec.wcen[:] = centre
    rec.wab[:] = [float(a.max()) if len(a) else 0.0, bmax]
    rec.wB[:] = B
    return rec


def release(rec: WarmRecord) -> None:
    """Reset what a record closing wrote (the tables the kernel reads before writing) for the next one."""
    t, nc = int(rec.wfin[3]) + 2, int(rec.wfin[4])
    rec.wm[:t] = np.inf
    rec.ck_idx[:t] = -1
    rec.ck_m[:nc] = np.inf
    rec.ck_links[:nc] = False
    rec.wfin[:] = 0


def off_record(engine) -> WarmRecord:
    """Minimal arrays for `wmode=0` (nothing is read or written; kept on the engine)."""
    got = getattr(engine, "_warm_off", None)
    if got is not None:
        return got
    z1, zi = np.zeros((1, KB)), np.zeros((1, 4), np.int64)
    got = WarmRecord(np.zeros(3), np.zeros(2), np.zeros(KB), np.zeros(len(engine.geom_rbound)), z1,
                      np.zeros((1, 1)), np.zeros((1, 1)), zi, np.zeros((1, 1), np.bool_), np.zeros((1, 1), np.bool_),
                      np.zeros(5, np.int64), np.zeros(1), np.zeros(1), np.zeros(1, np.bool_),
                      np.full((1, 1), -1, np.int64), np.zeros((1, 1)), np.zeros(1, np.bool_), np.zeros((1, 1), np.bool_),
                      np.zeros((1, KB)), np.zeros(2, np.int64), np.zeros(1, np.int64))
    engine._warm_off = got
    return got


def resume_ticks(rec: WarmRecord, a, b) -> tuple[np.ndarray, np.ndarray]:
    """Per copy `(a (N,) m, b (N,))`: where its closing starts (`close_batch`'s `wstart`): -1 from
    scratch, 0 at the nominal's final state (every iteration certified), t ≥ 2 at the start of the
    nominal's iteration t (the first one not certified for the copy); and its column of the record
    table (`wk`: the first grid value `wB[k] ≥ b`; KB - 1 with no start where none is)."""
    N = len(a)
    ks = np.minimum(np.searchsorted(rec.wB, b, side="left"), KB - 1).astype(np.int64)
    if rec.wfin[0] != 1:
        return np.full(N, -1, np.int64), ks
    nt = int(rec.wfin[3])
    ok = rec.wm[1:nt + 1][:, ks] > np.asarray(a)[None, :]  # (ticks, N): iteration certified for the copy
    first = np.where(ok.all(axis=0), -1, np.argmin(ok, axis=0))  # the first that is not, or -1
    out = np.where(first < 0, 0, first + 1).astype(np.int64)
    out[out == 1] = -1
    out[~(rec.wB[ks] >= b)] = -1
    return out, ks
