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
