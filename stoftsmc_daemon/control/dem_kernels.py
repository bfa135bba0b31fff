"""The DEM's arithmetic (eq. 32), compiled with numba: DEM-FTSMC's own state and its estimate.

The common buffer ``b`` has the rows of :mod:`.law_kernels`; ``s`` is the law's own state,
rows :data:`STATE` (the previous tick's e2, reference acceleration and ``f + M⁻¹τ``, and the time
since the last measured e2 beyond the tick), which persist and travel with the log's controller state.
"""

from __future__ import annotations

from stoftsmc_base.jit import njit

from .law_kernels import E2, ELAPSED, STALE, ZS3, Buf, tracking_errors
from .state import Row

#: DEM-FTSMC's own state rows (:attr:`..laws.law.Law.state`), in the order of the constants below
STATE = (Row("e2_prev", "rad/s", True), Row("a_ref_prev", "rad/s^2", True), Row("drift_prev", "rad/s^2", True),
         Row("blind_time", "s", True))
E2PREV, ARPREV, DRIFTPREV, BLINDT = range(len(STATE))


@njit(cache=True)
def dem_estimate(b: Buf, s: Buf, q: Buf, q_ref: Buf, v_ref: Buf, have_prev: bool) -> None:
    """Errors (eq. 6) and the DEM estimate (eq. 32) into ``ZS3``, which eq. 24 then subtracts::

        z3(k) = −(e2(k) − e2(k−1))/Δt + ẍr(k−1) − (f + M⁻¹τ)(k−1)

    Δt the time since the last step (``ELAPSED``: h on a nominal tick). On a stale joint the estimate
    is dropped (z3 = 0, kept in ``ZS3`` for :func:`dem_store`): a held velocity is no measured
    acceleration, and the last estimate is one sample's difference quotient, as noisy as the
    velocity over h; held through a burst it is a random torque held (measured: held, an 8-tick
    burst kicked the wrist past its speed limit; dropped, the law rode it out).

    The first fresh sample after stale ticks differences against the e2 eq. 7 predicted over them
    with z3 = 0, so the change carries the disturbance of the whole blind time ``T = BLINDT + Δt``;
    eq. 32 over T: ``(e2(k−1) − e2(k))/T + (Δt/T)(ẍr − f − M⁻¹τ)(k−1)`` (T = Δt on a nominal tick:
    the same bits). Divided by Δt alone it was T/Δt times the disturbance: after 15 stale ticks a
    15x estimate that saturated the shoulder.
    """
    for i in range(q.shape[0]):
        _, e2 = tracking_errors(b, i, q, q_ref, v_ref)
        if not have_prev or b[STALE, i] != 0.0:
            z3 = 0.0
        else:
            dt = b[ELAPSED, i]
            if s[BLINDT, i] == 0.0:   # eq. 32 as written (the same bits as before the blind time)
                z3 = (s[E2PREV, i] - e2) / dt + s[ARPREV, i] - s[DRIFTPREV, i]
            else:
                t = s[BLINDT, i] + dt
                z3 = (s[E2PREV, i] - e2) / t + (dt / t) * (s[ARPREV, i] - s[DRIFTPREV, i])
        b[ZS3, i] = z3


@njit(cache=True)
def dem_store(b: Buf, s: Buf, a_ref: Buf, drift: Buf) -> None:
    """Keep tick k's ``e2``, ``ẍr`` and ``f + M⁻¹τ`` for the DEM estimate of tick k+1 (eq. 32).

    A stale joint keeps instead the ``e2`` that eq. 7 predicts from the last one with the held
    estimate, ``e2 + Δt (ẍr − drift − z3)`` (no extrapolated velocity enters the difference).
    """
    for i in range(b.shape[1]):
        if b[STALE, i] != 0.0:
            s[E2PREV, i] += b[ELAPSED, i] * (s[ARPREV, i] - s[DRIFTPREV, i] - b[ZS3, i])
            s[BLINDT, i] += b[ELAPSED, i]
        else:
            s[E2PREV, i] = b[E2, i]
            s[BLINDT, i] = 0.0
        s[ARPREV, i] = a_ref[i]
        s[DRIFTPREV, i] = drift[i]


def warm_up() -> None:
    """Compile (or load from cache) the kernels before a real-time loop starts."""
    import numpy as np

    from .law_kernels import ROWS

    n = 6
    b, s, z = np.zeros((ROWS, n)), np.zeros((len(STATE), n)), np.zeros(n)
    b[ELAPSED] = 1e-3
    dem_estimate(b, s, z, z, z, True)
    dem_store(b, s, z, z)
