"""Scalar kernels of the references: one time in, one ``(n,)`` row each of x_r, ẋ_r, ẍ_r out.

Compiled with numba (:mod:`stoftsmc_base.jit`) as loops over the joints, so the daemon's
per-tick :meth:`~.kinds.Reference.sample` builds no arrays; the offline
table calls the same kernels row by row, hence the same bits.
"""

from __future__ import annotations

import math

import numpy as np

from stoftsmc_base.jit import njit


@njit(cache=True)
def hold(q0, q, v, a):
    for i in range(q.shape[0]):
        q[i] = q0[i]
        v[i] = 0.0
        a[i] = 0.0


@njit(cache=True)
def sinusoid(t, q0, amp, w, q, v, a):
    """``q0 + A (1 − cos ωt)`` and its derivatives."""
    for i in range(q.shape[0]):
        wt = w[i] * t
        c, s = math.cos(wt), math.sin(wt)
        q[i] = q0[i] + amp[i] * (1.0 - c)
        v[i] = amp[i] * w[i] * s
        a[i] = amp[i] * w[i] ** 2 * c


@njit(cache=True)
def quintic_waypoints(t, times, points, q, v, a):
    """Rest-to-rest quintic from ``points[i]`` at ``times[i]`` to ``points[i+1]``; hold after the last."""
    m = times.shape[0]
    if t >= times[m - 1]:
        for j in range(q.shape[0]):
            q[j] = points[m - 1, j]
            v[j] = 0.0
            a[j] = 0.0
        return
    i = 0                                   # the segment: last i with times[i] <= t, in 0..m-2
    while i < m - 2 and times[i + 1] <= t:
        i += 1
    t0 = times[i]
    T = times[i + 1] - t0
    tau = min(max((t - t0) / T, 0.0), 1.0)
    p = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    dp = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / T
    ddp = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / T ** 2
    for j in range(q.shape[0]):
        d = points[i + 1, j] - points[i, j]
        q[j] = points[i, j] + d * p
        v[j] = d * dp
        a[j] = d * ddp


@njit(cache=True)
def periodic_table(t, h, qs, vs, acs, q, v, a):
    """Row ``round(t/h) mod len`` of a tabulated period; at t = 0 at rest (v = 0)."""
    k = np.int64(np.rint(t / h))
    i = k % qs.shape[0]
    for j in range(q.shape[0]):
        q[j] = qs[i, j]
        v[j] = 0.0 if k == 0 else vs[i, j]
        a[j] = acs[i, j]
