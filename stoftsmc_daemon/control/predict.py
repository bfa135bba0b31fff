"""Delay compensation: the state where the new torque will act, compiled with numba.

Derivation: docs/delay-compensation.md. With a d-tick actuation pipeline the torque
computed at tick k acts over [k+d, k+d+1]; the torques τ(k−d) … τ(k−1) are in
flight. A delay-compensated law (``sto-ftsmc-dc``, ``sto-lsmc-dc``) per tick:

1. the torque acting now, τ(k−d), is the oldest of the pipeline (it is what the STO
   of eq. 12 must be fed: ``drift = f + M⁻¹ τ(k−d)``);
2. accelerations ``acc[j] = f + M⁻¹ τ(k−d+j)``, j = 0..d−1, of the torques in flight
   (one ``aba`` each at the tick's measured state; ``acc[0]`` is the STO's drift);
3. :func:`predict_ahead` — eq. 5 run d ticks ahead with ``z3`` for d (doc eq. P1);
4. :func:`extrapolate_reference` — the reference at k+d from its value, rate and
   acceleration at k (doc eq. P2);
5. the paper's law (``law_kernels.sliding_mode_acceleration`` + ``torque_from_acceleration``)
   on the predicted state: ``s(k+d+1) = λ s(k+d)`` (doc eq. P3).

Same buffer layout as :mod:`.law_kernels`.
"""

from __future__ import annotations

from stoftsmc_base.jit import njit

from .law_kernels import ZS3, Buf, V


@njit(cache=True)
def predict_ahead(b: Buf, q: Buf, acc: Buf, h: float, q_hat: Buf) -> None:
    """Doc eq. P1: from ``x1 = q``, ``x2 = b[V]`` (the law's velocity) and ``z3 = b[ZS3]``::

        for j in 0 .. d−1:   x1 ← x1 + h x2;   x2 ← x2 + h (acc[j] + z3)

    ``q_hat`` ← x1(k+d), ``b[V]`` ← x2(k+d) (the law then reads its velocity there).
    ``acc`` is ``(d, n)``, oldest torque first; d = 0 leaves the state as measured.
    """
    d = acc.shape[0]
    for i in range(q.shape[0]):
        x1 = q[i]
        x2 = b[V, i]
        z3 = b[ZS3, i]
        for j in range(d):
            x1 += h * x2
            x2 += h * (acc[j, i] + z3)
        q_hat[i] = x1
        b[V, i] = x2


@njit(cache=True)
def extrapolate_reference(q_ref: Buf, v_ref: Buf, a_ref: Buf, t: float, q_out: Buf, v_out: Buf) -> None:
    """Doc eq. P2: ``x_r(k+d) ≈ x_r + t ẋ_r + t²/2 ẍ_r``, ``ẋ_r(k+d) ≈ ẋ_r + t ẍ_r``, t = d h."""
    for i in range(q_ref.shape[0]):
        q_out[i] = q_ref[i] + t * v_ref[i] + 0.5 * t * t * a_ref[i]
        v_out[i] = v_ref[i] + t * a_ref[i]


def warm_up() -> None:
    """Compile (or load from cache) the kernels before a real-time loop starts."""
    import numpy as np

    from .law_kernels import ROWS

    n = 6
    b, z = np.zeros((ROWS, n)), np.zeros(n)
    predict_ahead(b, z, np.zeros((1, n)), 1e-3, z.copy())
    extrapolate_reference(z, z, z, 1e-3, z.copy(), z.copy())
