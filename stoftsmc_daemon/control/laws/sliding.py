"""What the three sliding-mode laws share: the surface, eq. 24's acceleration and the STO gains.

``u = [(1 + h c1) e2 + c1 e1 + c2 sig^α(e1 + h e2) − λ s] / h + ẍr − z3`` (eq. 24,
or eq. 34 without the terminal term), then ``τ = M u + nle`` and saturation; the
estimate ``z3`` comes from the law's estimator (STO eq. 12 or DEM eq. 32), which
sees the torque actually applied. The arithmetic is in :mod:`..law_kernels`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from pydantic import ValidationInfo

from stoftsmc_base.config_schema import Section, Vector, fail

from .. import law_kernels as K
from .law import Law
from .search import Search


def check_c1(c1: np.ndarray, info: ValidationInfo) -> np.ndarray:
    """The paper's condition 0 < h·c1i < 1 (below eq. 21 and 33), with h from the config's top level."""
    h = (info.context or {}).get("h")
    if h:
        for i, x in enumerate(c1):
            if h * x >= 1.0:
                raise fail(f"expected 0 < h*C1 < 1, got h*C1 = {h * x:g} (h = {h:g} s, so C1 < {1 / h:g})",
                           key=f"[{i}]")
    return c1


class StoGains(Section):
    """Discrete-time super-twisting observer gains (eq. 12), per-joint diagonals."""

    L1: Vector(0, lo_open=True)
    L2: Vector(0, lo_open=True)
    L3: Vector(0, lo_open=True)
    L4: Vector(0, lo_open=True)

    search: ClassVar[dict[str, Search]] = {"L3": Search(lo=0.05, hi=1.5, log=False)}   # tune's search


def fill_surface(g: np.ndarray, c1: np.ndarray, c2: Any, h: float) -> None:
    """Gain rows of eq. 21/24 (eq. 33/34 with ``c2 = 0``)."""
    g[K.C1] = c1
    g[K.C2] = c2
    g[K.K_E2] = (1.0 + h * c1) / h     # eq. 24's gain on e2
    g[K.K_E1] = c1 / h                 # and on e1
    g[K.C2_H] = g[K.C2] / h


def fill_observer(g: np.ndarray, sto: StoGains, h: float) -> None:
    """Gain rows of eq. 12 (h·L1 and h·L2 premultiplied)."""
    g[K.HL1] = h * sto.L1
    g[K.HL2] = h * sto.L2
    g[K.L3] = sto.L3
    g[K.L4] = sto.L4


class SlidingModeLaw(Law):
    """Errors, surface and eq. 24's torque, then the subclass's estimator update.

    Non-nominal ticks (the STO laws; the DEM overrides both): see :attr:`on_gap`, :attr:`on_stale`.
    Why sub-steps of eq. 12 with no correction over the held periods, not eq. 12 once with h
    replaced by the elapsed time: the correction terms need x2 at each of those instants and
    there is none; scaling them by the number of periods would multiply the linear injection
    ``L3 x̃2`` past the range where eq. 13 contracts (L3 < 1 per sample). With x̃2 = 0 the m
    steps are the exact open-loop prediction of eq. 5 under the held torque with d ≈ z3 held
    (Assumption 1: d moves by O(h) per period). The surface and eq. 24 keep h: the torque now
    computed acts until the next SYNC, one period on (a later next tick is that tick's gap).
    """

    terminal: ClassVar[bool] = True        # FTSMC surface (eq. 21); False: LSMC (eq. 33)
    alpha: float = 0.5
    on_gap = ("STO propagated over the held periods with the torque last output (eq. 12 sub-steps, "
              "correction zero: no sample); eq. 24 for the next period h; rate limit over the elapsed time")
    on_stale = ("STO correction skipped on the stale joint (open-loop eq. 12 with the applied torque, z3 held); "
                "the law runs on that prediction: x1 moved on at the last velocity, x2 = z2 (eq. 5)")

    def coast(self, q: np.ndarray, periods: int) -> None:
        """The STO over the held periods: the drives held ``TAUPREV``, the torque last output."""
        b = self.buf
        K.sto_coast(b, self.model.aba(q, self._x2, b[K.TAUPREV]), self.h, periods)

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        b, m = self.buf, self.model
        seen = self.torque_seen()
        self.estimate(q, q_ref, v_ref, k)
        K.sliding_mode_acceleration(b, self.g, q, q_ref, v_ref, a_ref, self.h, self.alpha, self.relaxation,
                                    self.terminal)
        bits = K.torque_from_acceleration(b, m.mass_matrix(q), m.nle(q, self._v))
        self.update_estimate(m.aba(q, self._x2, seen), a_ref)
        return bits

    def torque_seen(self) -> np.ndarray:
        """The torque the estimator is fed this tick, taken before the output stage runs: by default
        the one actually applied (after saturation), ``TAU``, a view read after it."""
        tau: np.ndarray = self._tau
        return tau

    def estimate(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, k: int) -> None:
        """This tick's ``z3`` into ``ZS3`` before eq. 24 subtracts it; the STO's is already there
        (its state, eq. 12), so nothing by default."""

    def update_estimate(self, drift: np.ndarray, a_ref: np.ndarray) -> None:
        """``drift = f + M⁻¹τ`` at the measured state; the STO update (eq. 12) by default."""
        K.sto_update(self.buf, self.g, drift, self.h)
