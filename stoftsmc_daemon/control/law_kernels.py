"""The arithmetic of one control tick, compiled with numba.

Six joints make numpy's per-call overhead (≈0.4 µs per ufunc) dominate the
tick, so each equation is written once as a per-joint loop and compiled
(:mod:`stoftsmc_base.jit`: ``cache=True``, compiled once per machine). The loops
read like the paper's diagonal-gain equations.

State is one ``(ROWS, n)`` float64 buffer per controller, its rows :data:`COMMON` (the
controller's own: what every law reads or writes), and the gains one ``(GROWS, n)`` buffer, so
each call passes few arguments. A law's own state is a separate array with the law's own row
constants (:mod:`.state`; e.g. :mod:`.dem_kernels`, :mod:`.elastic_kernels`).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from stoftsmc_base.jit import njit

from .state import Row

Buf = npt.NDArray[np.float64]   # a float64 vector, or a (rows, n) buffer

#: The controller's common rows, in buffer order (numba freezes the row constants below at compile
#: time). The persistent ones, ZS2..AGE, are contiguous: the log's resume state copies them as one slice.
COMMON: tuple[Row, ...] = (
    Row("v", "rad/s", False),          # V: the law's velocity
    Row("e1", "rad", False),           # E1: x_r - q (eq. 6)
    Row("e2", "rad/s", False),         # E2: xdot_r - v
    Row("s", "rad/s", False),          # S: the sliding variable (eq. 21 / 33)
    Row("z2_used", "rad/s", False),    # Z2: the observer's z2 at the start of the tick
    Row("z3_used", "rad/s^2", False),  # Z3: the disturbance estimate the law used (eq. 24)
    Row("tau_cmd", "N*m", False),      # TAU_CMD: the law's output before the output stage
    Row("tau", "N*m", False),          # TAU: applied, after rate limit and clip
    Row("x2", "rad/s", False),         # X2: the observer's measured x2
    Row("u", "rad/s^2", False),        # U: the commanded acceleration (eq. 24)
    Row("z2", "rad/s", True),          # ZS2: the STO's z2 for the next tick (eq. 12)
    Row("z3", "rad/s^2", True),        # ZS3: the STO's z3 (the DEM's estimate) for the next tick
    Row("q_prev", "rad", True),        # QPREV: the position the last step ran on
    Row("tau_prev", "N*m", True),      # TAUPREV: the torque last output
    Row("age", "periods", True),       # AGE: periods since the STO's last corrected sample
    Row("limit", "N*m", False),        # LIMIT: the torque clip
    Row("rate", "N*m/s", False),       # RATE: the torque-rate limit
    Row("hold_after", "s", False),     # HOLD_AFTER
    Row("stale", "1", False),          # STALE
    Row("elapsed", "s", False),        # ELAPSED
    Row("blind", "periods", False),    # BLIND
    Row("hold", "1", False),           # HOLD
)
(V, E1, E2, S, Z2, Z3, TAU_CMD, TAU, X2, U, ZS2, ZS3, QPREV, TAUPREV, AGE,
 LIMIT, RATE, HOLD_AFTER, STALE, ELAPSED, BLIND, HOLD) = range(len(COMMON))
ROWS = len(COMMON)
PERSISTENT = slice(ZS2, AGE + 1)   # the common rows a log's resume state carries
# TAUPREV: N·m, the torque last output (after rate limit and clip); at tick 0 the gravity torque the
#   drives hold the arm with. AGE: periods since the STO's last corrected sample (1 nominally).
#   RATE: N·m/s, the torque-rate limit. STALE: 1.0 where this tick's
#   feedback of the joint missed its deadline. ELAPSED: s, the time since the last step
#   (periods · h: 1 + the ticks an overrun skipped). BLIND: periods since the joint's last fresh
#   sample (0 on a fresh tick). HOLD_AFTER: s; HOLD: 1.0 where BLIND · h > HOLD_AFTER in a law
#   that runs on dead reckoning (no STO), and the output stage then holds the joint's torque
#   (safety.extrapolate_stale_s: dead reckoning stops moving the position on there, compared the
#   same way; inf: never).
RATE_SHIFT = 16   # the output stage's result: bits 0.. saturation, bits RATE_SHIFT.. rate limit
# rows of the gain buffer
C1, C2, K_E2, K_E1, C2_H, HL1, HL2, L3, L4, KP, KD = range(11)
GROWS = 11

# velocity sources
SRC_DRIVE, SRC_DIFFERENCE, SRC_OBSERVER = 0, 1, 2


@njit(cache=True)
def sig(x: float, a: float) -> float:
    """``|x|^a · sign(x)`` with ``sign(0) = 0`` (Notations)."""
    # float ** float is Any to mypy (it may be complex); both bases here are positive.
    if x > 0.0:
        return float(x**a)
    if x < 0.0:
        return -float((-x) ** a)
    return 0.0


@njit(cache=True)
def sign(x: float) -> float:
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def tracking_errors(b: Buf, i: int, q: Buf, q_ref: Buf, v_ref: Buf) -> tuple[float, float]:
    """Joint i's ``e1 = x_r − q``, ``e2 = ẋ_r − v`` (eq. 6), stored in the buffer and returned."""
    e1 = q_ref[i] - q[i]
    e2 = v_ref[i] - b[V, i]
    b[E1, i] = e1
    b[E2, i] = e2
    return e1, e2


@njit(cache=True)
def measure_velocity(b: Buf, q: Buf, v_meas: Buf, h: float, k: int, source: int, periods: int,
                     stale: npt.NDArray[np.bool_], predict: bool, q_law: Buf) -> None:
    """Fill ``X2`` (the observer's measured x2), ``V`` (the law's velocity) and ``q_law`` (the
    law's position); save ``Z2`` pre-update; this tick's ``ELAPSED = periods · h`` (s since the
    last step) and ``STALE`` (1.0 where ``stale``). The difference velocity divides by the
    elapsed time, not by h.

    A stale joint's ``q``/``v_meas`` are the tick's dead reckoning of its last sample, not a
    measurement. With ``predict`` (a law with the STO) the law runs instead on the observer's
    open-loop prediction, which has the torque applied since in it: eq. 5's
    ``x1 = x1(prev) + Δt x2(prev)`` from the law's last position and velocity, and ``x2 = z2``.
    """
    n = q.shape[0]
    dt = periods * h
    for i in range(n):
        b[ELAPSED, i] = dt
        b[AGE, i] += periods
        st = stale[i]
        b[STALE, i] = 1.0 if st else 0.0
        b[BLIND, i] = b[BLIND, i] + periods if st else 0.0
        # a law that runs on dead reckoning holds its torque past the horizon; one with the STO runs
        # on its own prediction, which carries the applied torque, and goes on
        b[HOLD, i] = 1.0 if not predict and b[BLIND, i] * h > b[HOLD_AFTER, i] else 0.0
        if st and predict and k > 0:
            q_law[i] = b[QPREV, i] + dt * b[V, i]
            x2 = b[ZS2, i]
        else:
            q_law[i] = q[i]
            if source == SRC_DRIVE:
                x2 = v_meas[i]
            elif k == 0:
                x2 = 0.0  # no previous position: the arm starts at rest
            else:
                x2 = (q[i] - b[QPREV, i]) / dt
        b[X2, i] = x2
        b[QPREV, i] = q_law[i]
        b[Z2, i] = b[ZS2, i]
        b[V, i] = b[ZS2, i] if source == SRC_OBSERVER else x2


@njit(cache=True)
def after_coast(b: Buf, source: int, predict: bool) -> None:
    """After the STO was carried over skipped periods: the tick's ``Z2`` is the carried state, and
    so is the velocity of the observer source and of a stale joint predicted open loop."""
    for i in range(b.shape[1]):
        z2 = b[ZS2, i]
        b[Z2, i] = z2
        stale = predict and b[STALE, i] != 0.0
        if stale:
            b[X2, i] = z2
        if stale or source == SRC_OBSERVER:
            b[V, i] = z2


@njit(cache=True)
def sliding_mode_acceleration(b: Buf, g: Buf, q: Buf, q_ref: Buf, v_ref: Buf, a_ref: Buf, h: float, alpha: float,
                              lam: float, terminal: bool) -> None:
    """Errors (eq. 6), surface s (eq. 21, or 33 if not ``terminal``) and the commanded
    acceleration ``u`` of eq. 24 (or 34) from ``s(k+1) = λ s(k)``::

        u = [(1 + h c1) e2 + c1 e1 + c2 sig^α(e1 + h e2) − λ s] / h + ẍr − z3

    with ``z3 = ZS3``, the estimator's (the STO's state, eq. 12, or the DEM's estimate of this
    tick, :func:`.dem_kernels.dem_estimate`), copied to ``Z3``.
    The surface and eq. 24 keep h: the new torque acts until the next SYNC, one period on.
    """
    n = q.shape[0]
    for i in range(n):
        e1, e2 = tracking_errors(b, i, q, q_ref, v_ref)
        z3 = b[ZS3, i]
        b[Z3, i] = z3
        s = e2 + g[C1, i] * e1
        u = g[K_E2, i] * e2 + g[K_E1, i] * e1
        if terminal:
            s += g[C2, i] * sig(e1, alpha)
            u += g[C2_H, i] * sig(e1 + h * e2, alpha)
        b[S, i] = s
        b[U, i] = u - (lam / h) * s + a_ref[i] - z3


@njit(cache=True)
def computed_torque_acceleration(b: Buf, g: Buf, q: Buf, q_ref: Buf, v_ref: Buf, a_ref: Buf) -> None:
    """``u = ẍr + Kd e2 + Kp e1`` (computed torque; Kp 1/s², Kd 1/s)."""
    for i in range(q.shape[0]):
        e1, e2 = tracking_errors(b, i, q, q_ref, v_ref)
        b[U, i] = a_ref[i] + g[KD, i] * e2 + g[KP, i] * e1


@njit(cache=True)
def torque_command(b: Buf, M: Buf, nle: Buf) -> None:
    """``τ_cmd = M u + nle`` (eq. 24: M·(−f) = nle, eq. 4), before the output stage."""
    n = M.shape[0]
    for i in range(n):
        acc = nle[i]
        for j in range(n):
            acc += M[i, j] * b[U, j]
        b[TAU_CMD, i] = acc


@njit(cache=True)
def torque_from_acceleration(b: Buf, M: Buf, nle: Buf) -> int:
    """:func:`torque_command`, then the output stage once (:func:`saturate`); returns its bits."""
    torque_command(b, M, nle)
    return saturate(b)


@njit(cache=True)
def pd_gravity_torque(b: Buf, g: Buf, q: Buf, q_ref: Buf, v_ref: Buf, grav: Buf) -> int:
    """``τ_cmd = Kp e1 + Kd e2 + g(q)`` (PD + gravity; Kp N·m/rad, Kd N·m·s/rad), then saturate."""
    for i in range(q.shape[0]):
        e1, e2 = tracking_errors(b, i, q, q_ref, v_ref)
        b[TAU_CMD, i] = g[KP, i] * e1 + g[KD, i] * e2 + grav[i]
    return saturate(b)


@njit(cache=True)
def saturate(b: Buf) -> int:
    """Every law's output stage: rate limit, then ``τ = clip(τ, −limit, limit)``; ``TAUPREV ← τ``.

    Rate limit: ``|τ − τ_prev| ≤ RATE · ELAPSED`` (N·m/s times the real time since the last
    output, so a tick after skipped ones may move by as much as the held periods allow).
    A joint of a law without the STO, without a fresh sample for longer than ``HOLD_AFTER``
    (``HOLD``), keeps ``τ_prev``: its position is no longer moved on (dead reckoning's horizon),
    so what the law computes there answers an error that grows only because the reference moves
    on while the position is held; answered, the real arm follows the push blind (a PD + gravity
    e2e run at h = 2 ms whose feedback stopped for 62 ms: joint 6's torque ramped from 0.17 to
    5.4 N·m, and the wrist was at 7.5 rad/s when feedback came back). Flagged as a rate limit.
    Returns bit i where joint i was clipped, bit ``RATE_SHIFT + i`` where it was rate limited.
    NaN passes through unlimited and unclipped, so the caller's finiteness check still sees it.
    """
    bits = 0
    for i in range(b.shape[1]):
        t, lim = b[TAU_CMD, i], b[LIMIT, i]
        step = 0.0 if b[HOLD, i] != 0.0 else b[RATE, i] * b[ELAPSED, i]
        prev = b[TAUPREV, i]
        if t > prev + step:
            t = prev + step
            bits |= 1 << (RATE_SHIFT + i)
        elif t < prev - step:
            t = prev - step
            bits |= 1 << (RATE_SHIFT + i)
        if t > lim:
            t = lim
            bits |= 1 << i
        elif t < -lim:
            t = -lim
            bits |= 1 << i
        b[TAU, i] = t
        b[TAUPREV, i] = t
    return bits


@njit(cache=True)
def sto_update(b: Buf, g: Buf, drift: Buf, h: float) -> None:
    """Super-twisting observer, eq. 12, with ``x̃2 = x2 − z2`` and ``drift = f + M⁻¹τ``::

        z2(k+1) = z2 + h (drift + z3) + h L1 sig^½(x̃2) + L3 x̃2
        z3(k+1) = z3 + h L2 sign(x̃2) + L4 x̃2

    On a stale joint (``STALE``) there is no x2(k): its x2 is the last sample held or moved on
    by dead reckoning, an extrapolation, not a measurement. The correction is skipped
    (``x̃2 := 0``): eq. 12 becomes the open-loop prediction of eq. 5 with the torque applied
    and ``d ≈ z3`` (Assumption 1), ``z2 += h (drift + z3)``, ``z3`` held.

    The first sample after m periods without a correction (stale ticks, skipped ones: ``AGE``)
    carries the prediction error of all m; the z3 correction takes it as m periods' worth,
    ``(h L2 sign(x̃2) + L4 x̃2) / m``, the per-period innovation eq. 13's contraction is
    designed for (taken at once, it overshoots and rings), z2 the whole of it (its velocity
    is off by x̃2 now). m = 1 on a nominal tick: eq. 12 as written.
    """
    for i in range(b.shape[1]):
        if b[STALE, i] != 0.0:
            xt, w = 0.0, 0.0
        else:
            xt = b[X2, i] - b[ZS2, i]
            w = 1.0 / b[AGE, i] if b[AGE, i] > 1.0 else 1.0
            b[AGE, i] = 0.0
        z3 = b[ZS3, i]
        sig_half = math.sqrt(xt) if xt >= 0.0 else -math.sqrt(-xt)  # sig^½, sqrt is exact and fast
        b[ZS2, i] += h * (drift[i] + z3) + g[HL1, i] * sig_half + g[L3, i] * xt
        # summed term by term as eq. 12 is written (w = 1: the same bits as without the weight)
        b[ZS3, i] = z3 + w * g[HL2, i] * sign(xt) + w * g[L4, i] * xt


@njit(cache=True)
def sto_coast(b: Buf, drift: Buf, h: float, m: int) -> None:
    """The STO over ``m`` periods without a sample (ticks an overrun skipped; the drives held the
    torque whose ``drift = f + M⁻¹τ`` is given): ``m`` steps of eq. 12 with ``x̃2 := 0``, i.e.
    ``z2 += m h (drift + z3)``, ``z3`` held.

    With x̃2 = 0 each step adds the same ``h (drift + z3)`` (z3 does not move and the drift is
    taken once, at this tick's state: it changes by O(h) per period, Remark 1), so the m
    sub-steps and the one step over m·h are the same number; the sum is written as a product.
    """
    for i in range(b.shape[1]):
        b[ZS2, i] += m * h * (drift[i] + b[ZS3, i])


def warm_up() -> None:
    """Compile (or load from cache) every kernel before a real-time loop starts."""
    n = 6
    b, g = np.zeros((ROWS, n)), np.ones((GROWS, n))
    z, m = np.zeros(n), np.eye(n)
    b[LIMIT] = 1.0
    measure_velocity(b, z, z, 1e-3, 1, SRC_DIFFERENCE, 1, np.zeros(n, dtype=np.bool_), True, z.copy())
    after_coast(b, SRC_DRIVE, True)
    sliding_mode_acceleration(b, g, z, z, z, z, 1e-3, 0.5, 0.0, True)
    torque_command(b, m, z)
    computed_torque_acceleration(b, g, z, z, z, z)
    torque_from_acceleration(b, m, z)
    pd_gravity_torque(b, g, z, z, z, z)
    sto_update(b, g, z, 1e-3)
    sto_coast(b, z, 1e-3, 2)
