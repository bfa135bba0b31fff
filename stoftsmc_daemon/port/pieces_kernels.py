"""Compiled kernels of a piecewise-polynomial joint motion (the command port's motions).

A motion is, per joint ``j``, pieces ``p`` starting at ``brk[j, p]`` (s, from the motion's
start; unused trailing pieces start at +inf) with ``q(τ) = Σ_i coef[j, p, i] τ^i``, ``τ = t −
brk[j, p]``, degree ≤ 5: ruckig's constant-jerk phases are cubics, a waypoint segment is a
quintic, a hold is a constant. The last used piece extends for ever (a hold, at rest).
Each joint's piece is found by bisection: a sample costs O(log pieces) and allocates nothing.
"""

from __future__ import annotations

import numpy as np

from stoftsmc_base.jit import njit


@njit(cache=True)
def _piece(brk, j, t):
    """Last piece p of joint j with brk[j, p] <= t (0 when t is before every break)."""
    lo, hi = 0, brk.shape[1] - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if brk[j, mid] <= t:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def evaluate(t, brk, coef, q, v, a):
    """[RT] q, v, a (each (n,)) of the motion at ``t`` s from its start."""
    for j in range(q.shape[0]):
        p = _piece(brk, j, t)
        x = t - brk[j, p]
        c0, c1, c2 = coef[j, p, 0], coef[j, p, 1], coef[j, p, 2]
        c3, c4, c5 = coef[j, p, 3], coef[j, p, 4], coef[j, p, 5]
        q[j] = c0 + x * (c1 + x * (c2 + x * (c3 + x * (c4 + x * c5))))
        v[j] = c1 + x * (2.0 * c2 + x * (3.0 * c3 + x * (4.0 * c4 + x * 5.0 * c5)))
        a[j] = 2.0 * c2 + x * (6.0 * c3 + x * (12.0 * c4 + x * 20.0 * c5))


@njit(cache=True, nogil=True)   # the port's thread checks a plan without holding the loop's GIL
def first_violation(brk, coef, t_end, dt, lower, upper, vmax, amax, jmax):
    """[non-RT] The first grid time ``i·dt`` in [0, t_end] (and t_end itself) where a joint leaves its limits.

    Returns (kind, joint, t): kind 0 none, 1 below lower, 2 above upper, 3 velocity, 4 acceleration,
    5 jerk (each limit a (n,) array; a margin of 1e-9 relative absorbs rounding at the limit).
    """
    n = brk.shape[0]
    steps = int(np.ceil(t_end / dt)) if t_end > 0.0 else 0
    for i in range(steps + 1):
        t = min(i * dt, t_end)
        for j in range(n):
            p = _piece(brk, j, t)
            x = t - brk[j, p]
            c0, c1, c2 = coef[j, p, 0], coef[j, p, 1], coef[j, p, 2]
            c3, c4, c5 = coef[j, p, 3], coef[j, p, 4], coef[j, p, 5]
            q = c0 + x * (c1 + x * (c2 + x * (c3 + x * (c4 + x * c5))))
            v = c1 + x * (2.0 * c2 + x * (3.0 * c3 + x * (4.0 * c4 + x * 5.0 * c5)))
            a = 2.0 * c2 + x * (6.0 * c3 + x * (12.0 * c4 + x * 20.0 * c5))
            jk = 6.0 * c3 + x * (24.0 * c4 + x * 60.0 * c5)
            if q < lower[j] - 1e-9:
                return 1, j, t
            if q > upper[j] + 1e-9:
                return 2, j, t
            if abs(v) > vmax[j] * (1.0 + 1e-9):
                return 3, j, t
            if abs(a) > amax[j] * (1.0 + 1e-9):
                return 4, j, t
            if abs(jk) > jmax[j] * (1.0 + 1e-9):
                return 5, j, t
    return 0, 0, 0.0
