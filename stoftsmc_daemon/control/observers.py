"""Disturbance estimators: the discrete-time super-twisting observer (eq. 12)
and the delayed estimation method (eq. 32).

Both estimate ``d`` of eq. 2–3, the lumped disturbance as an acceleration
(rad/s²); ``M·d`` is the disturbance torque ``τ_d``. Both are fed the torque
actually applied (after saturation), through ``drift = f + M⁻¹ τ`` which the
caller gets from one ``aba(q, v, τ)`` call.

State lives in the object; :meth:`update` works in place on preallocated
vectors (no allocation per tick).
"""

from __future__ import annotations

import numpy as np

from ..config import StoGains
from .signals import sig, sign


class SuperTwistingObserver:
    """Discrete-time STO, eq. 12.

    With ``x̃2 = x2 − z2``::

        z2(k+1) = z2 + h (f + M⁻¹τ + z3) + h L1 sig^½(x̃2) + L3 x̃2
        z3(k+1) = z3 + h L2 sign(x̃2) + L4 x̃2

    ``z2`` estimates the velocity ``x2`` (rad/s), ``z3`` the disturbance ``d``
    (rad/s²). Gains are per-joint diagonals, shapes ``(n,)``.
    """

    def __init__(self, gains: StoGains, h: float, n: int):
        self.h = h
        self.hL1 = h * np.asarray(gains.L1, dtype=np.float64)
        self.hL2 = h * np.asarray(gains.L2, dtype=np.float64)
        self.L3 = np.array(gains.L3, dtype=np.float64)
        self.L4 = np.array(gains.L4, dtype=np.float64)
        self.z2 = np.zeros(n)
        self.z3 = np.zeros(n)
        self._xt = np.zeros(n)
        self._a = np.zeros(n)
        self._b = np.zeros(n)

    def reset(self, z2: np.ndarray | None = None, z3: np.ndarray | None = None) -> None:
        """Initial state; an arm starting at rest has ``z2 = 0``, and ``z3 = 0`` knows nothing."""
        self.z2[:] = 0.0 if z2 is None else z2
        self.z3[:] = 0.0 if z3 is None else z3

    def estimate(self) -> np.ndarray:
        """``z3(k)``: the disturbance estimate the law uses at this tick (eq. 24)."""
        return self.z3

    def update(self, x2: np.ndarray, drift: np.ndarray) -> None:
        """Advance ``(z2, z3)`` from k to k+1 given the measured ``x2(k)`` and ``f + M⁻¹τ(k)``."""
        xt, a, b = self._xt, self._a, self._b
        np.subtract(x2, self.z2, out=xt)
        # z2 += h (drift + z3) + h L1 sig^½(x̃2) + L3 x̃2, using the old z3
        np.add(drift, self.z3, out=a)
        a *= self.h
        sig(xt, 0.5, out=b, work=b)
        b *= self.hL1
        a += b
        np.multiply(self.L3, xt, out=b)
        a += b
        # z3 += h L2 sign(x̃2) + L4 x̃2
        sign(xt, out=b)
        b *= self.hL2
        self.z3 += b
        np.multiply(self.L4, xt, out=b)
        self.z3 += b
        self.z2 += a


class DelayedEstimator:
    """Delayed estimation method, eq. 32::

        z3(k) = d̂(k−1) = −(e2(k) − e2(k−1))/h + ẍr(k−1) − f(k−1) − M⁻¹ τ(k−1)

    At k = 0 there is no past tick and the estimate is zero. The caller calls
    :meth:`estimate` at the start of tick k and :meth:`update` after the
    applied torque of tick k is known.
    """

    def __init__(self, h: float, n: int):
        self.h = h
        self.z3 = np.zeros(n)
        self._e2_prev = np.zeros(n)
        self._ar_prev = np.zeros(n)
        self._drift_prev = np.zeros(n)
        self._have_prev = False
        # The DEM has no velocity estimate; z2 is logged as zero.
        self.z2 = np.zeros(n)

    def reset(self, z2: np.ndarray | None = None, z3: np.ndarray | None = None) -> None:
        self.z3[:] = 0.0 if z3 is None else z3
        self._have_prev = False

    def estimate_from(self, e2: np.ndarray) -> np.ndarray:
        """``z3(k)`` from this tick's ``e2(k)`` and the stored tick k−1 (eq. 32)."""
        if self._have_prev:
            z3 = self.z3
            np.subtract(self._e2_prev, e2, out=z3)
            z3 /= self.h
            z3 += self._ar_prev
            z3 -= self._drift_prev
        return self.z3

    def update(self, e2: np.ndarray, a_ref: np.ndarray, drift: np.ndarray) -> None:
        """Store tick k's ``e2``, ``ẍr`` and ``f + M⁻¹τ`` for the next estimate."""
        self._e2_prev[:] = e2
        self._ar_prev[:] = a_ref
        self._drift_prev[:] = drift
        self._have_prev = True
