"""The per-tick feedback checks of :class:`~.safety.Safety` as one compiled loop over the joints.

Twenty-odd six-element numpy calls cost ~20 µs a tick; this kernel does the same checks
in one call. It returns the first failed check, in :mod:`.safety`'s order, as
``code * 256 + joint`` (an int, no tuple to allocate); the reason text is built by the
caller, only on a fault.
"""

from __future__ import annotations

import math

from stoftsmc_base.jit import njit

OK, MISSING, DUPLICATE, NOT_ALIVE, FAULT_STATE, NOT_ENABLED, NON_FINITE, SOFT_LIMIT, OVERSPEED = range(9)
# codes below this are checked before the drive events, the others after
BEFORE_EVENTS = FAULT_STATE


@njit(cache=True)
def _first_max(x):
    j = 0
    for i in range(1, x.shape[0]):
        if x[i] > x[j]:
            j = i
    return j


@njit(cache=True)
def check_feedback(q, v, missing, duplicate, alive, fault, enabled, lower, upper, vmax,
                   missing_count, duplicate_count, missing_ticks, check_enabled):
    """Update the missing / duplicate counters in place, then check; returns ``code * 256 + j``.

    missing_count[j] = (count + 1) if fb.missing[j] else 0. duplicate_count[j] counts ticks
    with a duplicate, is reset by a tick of fresh single feedback and kept by a stale one.
    The joint named is the one with the largest count (counters) or the first that fails.
    """
    n = q.shape[0]
    for i in range(n):
        missing_count[i] = missing_count[i] + 1 if missing[i] else 0
    j = _first_max(missing_count)
    if missing_count[j] >= missing_ticks:
        return MISSING * 256 + j
    for i in range(n):
        if duplicate[i]:
            duplicate_count[i] += 1
        elif not missing[i]:
            duplicate_count[i] = 0
    j = _first_max(duplicate_count)
    if duplicate_count[j] >= missing_ticks:
        return DUPLICATE * 256 + j
    for i in range(n):
        if not alive[i]:
            return NOT_ALIVE * 256 + i
    for i in range(n):
        if fault[i] and not missing[i]:
            return FAULT_STATE * 256 + i
    if check_enabled:
        for i in range(n):
            if not enabled[i] and not missing[i]:
                return NOT_ENABLED * 256 + i
    s = 0.0
    for i in range(n):
        s += q[i] + v[i]
    if not math.isfinite(s):
        return NON_FINITE * 256
    for i in range(n):
        if q[i] < lower[i] or q[i] > upper[i]:
            return SOFT_LIMIT * 256 + i
    for i in range(n):
        if abs(v[i]) > vmax[i]:
            return OVERSPEED * 256 + i
    return OK


@njit(cache=True)
def finite(x):
    """True when every element of ``x`` is finite."""
    for i in range(x.shape[0]):  # noqa: SIM110 - numba compiles the loop, not a generator
        if not math.isfinite(x[i]):
            return False
    return True


def warm_up() -> None:
    """Compile (or load from cache) the kernels before a real-time loop starts."""
    import numpy as np

    z, b = np.zeros(6), np.zeros(6, dtype=bool)
    c = np.zeros(6, dtype=np.int64)
    check_feedback(z, z, b, b, ~b, b, ~b, z - 1.0, z + 1.0, z + 1.0, c, c.copy(), 3, True)
    finite(z)
