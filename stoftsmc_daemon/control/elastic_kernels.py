"""The arithmetic the elastic-joint law adds to eq. 12/24, compiled with numba (docs/elastic-joints.md).

The common buffer ``b`` has the rows of :mod:`.law_kernels`; ``s`` is the law's own state, rows
:data:`STATE`, which persist and travel with the log's controller state (replay can start at any
file): the torque in flight, ``VF`` the low-passed link velocity and ``QL`` the previous link position.
"""

from __future__ import annotations

from stoftsmc_base.jit import njit

from .law_kernels import ELAPSED, TAU_CMD, X2, Buf, V, saturate
from .state import Row

#: STO-FTSMC-EJ's own state rows (:attr:`..laws.law.Law.state`), in the order of the constants below
STATE = (Row("tau_in_flight", "N*m", True), Row("link_velocity", "rad/s", True), Row("link_q_prev", "rad", True))
FIFO, VF, QL = range(len(STATE))   # FIFO: the torque sent, not yet acting (one tick of delay at most)

# rows of the law's own gain buffer
G_A, G_KF = 0, 1


@njit(cache=True)
def link_velocity(b: Buf, s: Buf, g: Buf, q: Buf, h: float, first: bool) -> None:
    """Doc eq. E1: ``v̂(k) = v̂(k−1) + a ((q(k) − q(k−1))/Δt − v̂(k−1))``, a = 1 − exp(−2π f h), Δt = h
    (``ELAPSED``: periods · h after an overrun, so a skipped tick is no velocity spike).

    ``q`` is the link position (0x6064 of a dual-encoder drive); at the first tick the arm is at rest.
    Then ``X2`` and ``V`` (the law's and the observer's x2) are the link's velocity.
    """
    for i in range(q.shape[0]):
        if first:
            s[VF, i] = 0.0
        else:   # over the real time since the last sample: periods · h after an overrun (ELAPSED)
            dt = b[ELAPSED, i] if b[ELAPSED, i] > 0.0 else h
            s[VF, i] += g[G_A, i] * ((q[i] - s[QL, i]) / dt - s[VF, i])
        s[QL, i] = q[i]
        b[X2, i] = s[VF, i]
        b[V, i] = s[VF, i]


@njit(cache=True)
def add_motor_damping(b: Buf, s: Buf, g: Buf, v_motor: Buf) -> int:
    """Doc eq. E3: ``τ_cmd += −Kf (θ̇m − v̂)``, the fast damping of the joint's spring, then saturate."""
    for i in range(v_motor.shape[0]):
        b[TAU_CMD, i] -= g[G_KF, i] * (v_motor[i] - s[VF, i])
    return saturate(b)


def warm_up() -> None:
    """Compile (or load from cache) the kernels before a real-time loop starts."""
    import numpy as np

    from .law_kernels import LIMIT, ROWS

    n = 6
    b, s, g, z = np.zeros((ROWS, n)), np.zeros((len(STATE), n)), np.zeros((2, n)), np.zeros(n)
    b[LIMIT] = 1.0
    link_velocity(b, s, g, z, 1e-3, True)
    add_motor_damping(b, s, g, z)
