"""DEM-FTSMC: the FTSMC of eq. 21–24 with the one-step difference estimate of eq. 32
``z3(k) = −(e2(k) − e2(k−1))/h + ẍr(k−1) − (f + M⁻¹τ)(k−1)`` instead of the STO.

``τ(k−1)`` in eq. 32 is the torque that acted over [k−1, k]. The paper's plant (eq. 5) applies the
torque of tick k−1 there, and so does this law by default (``dem.torque: commanded``). A CiA 402
drive applies it one tick later (``controller.actuation_delay_ticks`` 1): then the estimate is off
by ``M⁻¹(τ(k−1) − τ(k−2))``, and the loop has the pole pair of ``1 − z⁻¹ + z⁻²`` (|z| = 1 at
fs/6) that any surface feedback pushes out of the unit circle: no C1 or λ makes it stable
(check-config [6]: 1.167 at d = 1 with `tuned`). ``dem.torque: acting`` puts the torque that acted
in eq. 32 (with d = 1 the previous tick's output), so the estimate is eq. 32's again; with d = 0
both are the same.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stoftsmc_base.config_schema import Choice, Section
from stoftsmc_base.errors import ConfigError

from .. import dem_kernels as DK
from .. import law_kernels as K
from ..delay import SlidingLoop
from .sliding import SlidingModeLaw, fill_surface
from .sto_ftsmc import FtsmcGains


class DemGains(Section):
    """Which torque eq. 32 subtracts: the tick's own (the paper's plant) or the one that acted."""

    torque: Choice("commanded", "acting") = "commanded"


class Gains(Section):
    ftsmc: FtsmcGains
    dem: DemGains | None = None       # optional: without it, the paper's eq. 32 (commanded torque)


class DemFtsmc(SlidingModeLaw):
    name = "dem-ftsmc"
    group = "paper"
    Gains = Gains
    linear = SlidingLoop("ftsmc", estimator="dem")
    state = DK.STATE                  # the previous tick's e2, reference acceleration, f + M⁻¹τ; blind time
    on_gap = ("the DEM difference quotient of eq. 32 divides by the elapsed time, not h; eq. 24 for the "
              "next period h; rate limit over the elapsed time")
    on_stale = ("the DEM estimate is dropped on the stale joint (z3 = 0: one sample's difference quotient is "
                "too noisy to hold), and its stored e2 is the one eq. 7 predicts (no held velocity enters "
                "the difference); its torque is held once the joint is blind past dead reckoning's horizon")

    def coast(self, q: np.ndarray, periods: int) -> None:
        """Nothing to carry: the difference quotient reads ``ELAPSED``."""

    def set_gains(self, gains: Any) -> None:
        fill_surface(self.g, gains.ftsmc.C1, gains.ftsmc.C2, self.h)
        self.alpha = gains.ftsmc.alpha
        dem = gains.sections.get("dem")
        self.acting = dem is not None and dem.torque == "acting" and self.delay_ticks > 0
        if self.acting and self.delay_ticks > 1:
            raise ConfigError(f"gains.{gains.name}.dem.torque: acting supports an actuation delay of at most 1 "
                              f"tick, got controller.actuation_delay_ticks {self.delay_ticks}")
        self._acting_tau = np.zeros(self.n)   # N·m: the torque acting over [k, k+1] (d = 1: τ(k−1))

    @classmethod
    def warm_up(cls) -> None:
        DK.warm_up()

    def torque_seen(self) -> np.ndarray:
        if not self.acting:
            return super().torque_seen()
        # the last output, which the drive applies over [k, k+1], before the output stage overwrites it
        np.copyto(self._acting_tau, self.buf[K.TAUPREV])
        return self._acting_tau

    def estimate(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, k: int) -> None:
        DK.dem_estimate(self.buf, self.own, q, q_ref, v_ref, k > 0)

    def update_estimate(self, drift: np.ndarray, a_ref: np.ndarray) -> None:
        DK.dem_store(self.buf, self.own, a_ref, drift)
