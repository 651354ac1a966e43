"""Certified bounds on the distance from the origin to the convex hull of a wrench set (compiled).

Simox calls a grasp force closure when the origin lies within a small slack of the hull of its
wrenches. Deciding that exactly needs a min-norm-point solve (NNLS, ~1-5 ms through SciPy). Most
sets are far from the threshold either way, and Gilbert's algorithm (Frank–Wolfe with exact line
search on the min-norm-point problem) certifies them in microseconds: every iterate `x` is a point
of the hull (so `|x|` bounds the distance from above) and `min_i u·w_i` with `u = x/|x|` bounds it
from below (the hull lies beyond that plane). `hull_distance_decide` answers only when a bound
settles the comparison with the threshold, and otherwise says "undecided", so a caller falls back to
the exact solver: the decision is never changed, only skipped.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def hull_distance_decide(W: np.ndarray, threshold: float, max_iter: int = 400) -> int:
    """Is the distance from the origin to conv(rows of W) at most `threshold`?

    W: (m, 6) float64 wrench rows (any consistent units), m >= 1. Returns 1 (yes, certified by a
    hull point of norm <= threshold), 0 (no, certified by a plane that separates the hull from the
    ball of radius threshold), or -1 (undecided within `max_iter` iterations: ask an exact solver).
    Bounds are computed with a relative safety margin of 1e-9 of the wrenches' scale."""
    m, d = W.shape
    scale = 0.0
    for i in range(m):
        s = 0.0
        for k in range(d):
            s += W[i, k] * W[i, k]
        scale = max(scale, math.sqrt(s))
    eps = 1e-9 * max(scale, 1e-300)
    x = np.empty(d)
    best = np.inf
    j0 = 0
    for i in range(m):  # start at the row closest to the origin
        s = 0.0
        for k in range(d):
            s += W[i, k] * W[i, k]
        if s < best:
            best = s
            j0 = i
    for k in range(d):
        x[k] = W[j0, k]
    for _ in range(max_iter):
        xx = 0.0
        for k in range(d):
            xx += x[k] * x[k]
        nx = math.sqrt(xx)
        if nx + eps <= threshold:
            return 1
        # the support point of the hull in direction -x
        jmin = 0
        vmin = np.inf
        for i in range(m):
            v = 0.0
            for k in range(d):
                v += x[k] * W[i, k]
            if v < vmin:
                vmin = v
                jmin = i
        if vmin / nx - eps > threshold:
            return 0
        # exact line search on the segment x -> W[jmin]
        dd = 0.0
        xd = 0.0
        for k in range(d):
            diff = W[jmin, k] - x[k]
            dd += diff * diff
            xd += x[k] * diff
        if dd <= 0.0:
            return -1
        t = -xd / dd
        if t <= 0.0:
            return -1  # no progress possible: x is the min-norm point up to rounding
        if t > 1.0:
            t = 1.0
        for k in range(d):
            x[k] += t * (W[jmin, k] - x[k])
    return -1



@njit(cache=True)
def _affine_min_norm(W: np.ndarray, S: np.ndarray, k: int, alpha: np.ndarray) -> bool:
    """Affine weights of the point of least norm in aff(W[S[:k]]): solves the (k+1) x (k+1) system
    [[G, 1], [1ᵀ, 0]] [α; μ] = [0; 1] (G = Gram of the k rows) by Gaussian elimination with partial
    pivoting into `alpha[:k]`. False if the system is singular (affinely dependent rows)."""
    n = k + 1
    M = np.zeros((n, n + 1))
    scale = 0.0
    for a in range(k):
        for b in range(k):
            g = 0.0
            for d in range(W.shape[1]):
                g += W[S[a], d] * W[S[b], d]
            M[a, b] = g
            scale = max(scale, abs(g))
        M[a, k] = 1.0
        M[k, a] = 1.0
    M[k, n] = 1.0
    tiny = 1e-14 * max(scale, 1.0)
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(M[r, c]) > abs(M[piv, c]):
                piv = r
        if abs(M[piv, c]) <= tiny:
            return False
        if piv != c:
            for q in range(n + 1):
                tmp = M[c, q]
                M[c, q] = M[piv, q]
                M[piv, q] = tmp
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for q in range(c, n + 1):
                    M[r, q] -= f * M[c, q]
    for r in range(n - 1, -1, -1):
        v = M[r, n]
        for q in range(r + 1, n):
            v -= M[r, q] * M[q, n]
        M[r, n] = v / M[r, r]
    for a in range(k):
        alpha[a] = M[a, n]
    return True


@njit(cache=True)
def hull_distance_decide_wolfe(W: np.ndarray, threshold: float, max_iter: int = 200) -> int:
    """`hull_distance_decide` by Wolfe's min-norm-point algorithm (1976) instead of Gilbert's.

    W: (m, 6) float64 rows, m >= 1. Returns 1 / 0 / -1 with the same certificates and safety margin
    as `hull_distance_decide`: 1 if a convex combination x of the rows has |x| + margin <= threshold,
    0 if the plane through x's direction, min_i u·w_i (u = x/|x|), lies beyond threshold + margin,
    -1 otherwise (a degenerate corral, the iteration cap, or a distance within the margin of the
    threshold: ask an exact solver). Wolfe's method is finite: it ends at the exact min-norm point
    (up to rounding), so it settles interior sets (distance 0) that Gilbert's method approaches only
    slowly. The answer is never changed by the choice of method, only how often it is -1."""
    m, d = W.shape
    scale = 0.0
    for i in range(m):
        s = 0.0
        for q in range(d):
            s += W[i, q] * W[i, q]
        scale = max(scale, math.sqrt(s))
    eps = 1e-9 * max(scale, 1e-300)
    S = np.empty(d + 2, dtype=np.int64)  # the corral: at most d + 1 affinely independent rows (+1 entering)
    lam = np.zeros(d + 2)
    alpha = np.zeros(d + 2)
    x = np.empty(d)
    best = np.inf
    j0 = 0
    for i in range(m):
        s = 0.0
        for q in range(d):
            s += W[i, q] * W[i, q]
        if s < best:
            best = s
            j0 = i
    S[0] = j0
    lam[0] = 1.0
    k = 1
    for q in range(d):
        x[q] = W[j0, q]
    for _ in range(max_iter):
        xx = 0.0
        for q in range(d):
            xx += x[q] * x[q]
        nx = math.sqrt(xx)
        if nx + eps <= threshold:
            return 1
        jmin = 0
        vmin = np.inf
        for i in range(m):
            v = 0.0
            for q in range(d):
                v += x[q] * W[i, q]
            if v < vmin:
                vmin = v
                jmin = i
        if vmin / nx - eps > threshold:
            return 0
        if xx - vmin <= 1e-12 * scale * scale:  # x is the min-norm point up to rounding: undecided
            return -1
        for a in range(k):
            if S[a] == jmin:
                return -1
        if k == d + 2:
            return -1
        S[k] = jmin
        lam[k] = 0.0
        k += 1
        settled = False
        for _minor in range(d + 2):  # minor cycles: each drops at least one row of the corral
            if not _affine_min_norm(W, S, k, alpha):
                return -1
            pos = True
            for a in range(k):
                if alpha[a] <= 1e-12:
                    pos = False
            if pos:
                for a in range(k):
                    lam[a] = alpha[a]
                settled = True
                break
            theta = 1.0
            for a in range(k):
                if alpha[a] <= 1e-12:
                    den = lam[a] - alpha[a]
                    if den > 0.0:
                        theta = min(theta, lam[a] / den)
            kk = 0
            for a in range(k):
                v = lam[a] + theta * (alpha[a] - lam[a])
                if v > 1e-12:
                    S[kk] = S[a]
                    lam[kk] = v
                    kk += 1
            if kk == 0:
                return -1
            k = kk
        if not settled:
            return -1
        tot = 0.0
        for a in range(k):
            tot += lam[a]
        for q in range(d):
            v = 0.0
            for a in range(k):
                v += lam[a] * W[S[a], q]
            x[q] = v / tot
    return -1


@njit(cache=True)
def hull_distance_decide_many(W: np.ndarray, starts: np.ndarray, counts: np.ndarray, threshold: float,
                              wolfe: bool = False) -> np.ndarray:
    """`hull_distance_decide` of many wrench sets in one compiled call: `(len(starts),)` int8 of 1 / 0 / -1.

    W: (M, 6) float64, the sets' rows stacked; set s is rows `starts[s] : starts[s] + counts[s]`
    (counts >= 1); starts, counts: (S,) int64. Each answer is exactly `hull_distance_decide` of that
    slice (or `hull_distance_decide_wolfe` with `wolfe`; the same compiled code), without a Python
    crossing per set."""
    out = np.empty(len(starts), dtype=np.int8)
    for s in range(len(starts)):
        Ws = W[starts[s]:starts[s] + counts[s]]
        out[s] = hull_distance_decide_wolfe(Ws, threshold) if wolfe else hull_distance_decide(Ws, threshold)
    return out
