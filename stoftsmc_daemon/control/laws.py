"""Control laws as pure array functions (no I/O, no clocks, write into ``out``).

The equivalent-control sliding-mode laws and computed torque all have the
form ``τ = M(q)·u + nle(q, v)`` with a commanded acceleration ``u``; eq. 24's
``M·(−f)`` is ``nle`` (eq. 4), so no matrix solve is needed. The functions here
compute ``u`` (rad/s²) or, for PD + gravity, the torque directly. All vectors
are ``(n,)`` float64; gains are per-joint diagonals stored as ``(n,)``.

Surfaces (eq. 21 and 33)::

    FTSMC:  s = e2 + C1 e1 + C2 sig^α(e1)
    LSMC:   s = e2 + C1 e1

Equivalent control from ``s(k+1) = λ s(k)`` — the paper's eq. 22 is λ = 0 —
with the Euler error model eq. 7, solved for τ (eq. 23 → 24, and eq. 34)::

    u = [(I + h C1) e2 + C1 e1 + C2 sig^α(e1 + h e2) − λ s] / h + ẍr − z3
"""

from __future__ import annotations

import numpy as np

from .signals import sig


class SlidingModeLaw:
    """FTSMC (eq. 21, 24) or, with ``C2 = None``, LSMC (eq. 33, 34).

    ``relaxation`` is λ ∈ [0, 1) in ``s(k+1) = λ s(k)``; λ = 0 is the paper's law.
    """

    def __init__(self, h: float, C1: np.ndarray, C2: np.ndarray | None, alpha: float, relaxation: float):
        n = len(C1)
        self.h = h
        self.C1 = np.array(C1, dtype=np.float64)
        self.C2 = None if C2 is None else np.array(C2, dtype=np.float64)
        self.alpha = alpha
        self.lam = relaxation
        # (1 + h c1)/h and c1/h, the gains of eq. 24 on e2 and e1
        self._k_e2 = (1.0 + h * self.C1) / h
        self._k_e1 = self.C1 / h
        self._c2_h = None if self.C2 is None else self.C2 / h
        self._w = np.zeros(n)
        self._w2 = np.zeros(n)

    def surface(self, e1: np.ndarray, e2: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``s(k)``, eq. 21 (FTSMC) or eq. 33 (LSMC)."""
        np.multiply(self.C1, e1, out=out)
        out += e2
        if self.C2 is not None:
            sig(e1, self.alpha, out=self._w, work=self._w)
            self._w *= self.C2
            out += self._w
        return out

    def acceleration(self, e1: np.ndarray, e2: np.ndarray, s: np.ndarray, a_ref: np.ndarray,
                     z3: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Commanded acceleration ``u`` of eq. 24 (or 34); ``τ = M u + nle``."""
        w = self._w
        np.multiply(self._k_e2, e2, out=out)
        np.multiply(self._k_e1, e1, out=w)
        out += w
        if self._c2_h is not None:
            # C2 sig^α(e1(k+1)) with e1(k+1) = e1 + h e2 (eq. 7)
            np.multiply(e2, self.h, out=w)
            w += e1
            sig(w, self.alpha, out=w, work=self._w2)
            w *= self._c2_h
            out += w
        if self.lam:
            np.multiply(s, self.lam / self.h, out=w)
            out -= w
        out += a_ref
        out -= z3
        return out


class ComputedTorqueLaw:
    """Computed torque (the introduction's conventional baseline)::

        τ = M (ẍr + Kd e2 + Kp e1) + nle,  Kp in 1/s², Kd in 1/s.
    """

    def __init__(self, Kp: np.ndarray, Kd: np.ndarray):
        self.Kp = np.array(Kp, dtype=np.float64)
        self.Kd = np.array(Kd, dtype=np.float64)
        self._w = np.zeros(len(Kp))

    def acceleration(self, e1, e2, a_ref, out):
        np.multiply(self.Kp, e1, out=out)
        np.multiply(self.Kd, e2, out=self._w)
        out += self._w
        out += a_ref
        return out


class PDGravityLaw:
    """PD plus gravity compensation (the introduction's other baseline)::

        τ = Kp e1 + Kd e2 + g(q),  Kp in N·m/rad, Kd in N·m·s/rad.
    """

    def __init__(self, Kp: np.ndarray, Kd: np.ndarray):
        self.Kp = np.array(Kp, dtype=np.float64)
        self.Kd = np.array(Kd, dtype=np.float64)
        self._w = np.zeros(len(Kp))

    def torque(self, e1, e2, g, out):
        np.multiply(self.Kp, e1, out=out)
        np.multiply(self.Kd, e2, out=self._w)
        out += self._w
        out += g
        return out
