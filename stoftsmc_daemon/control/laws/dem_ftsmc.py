"""DEM-FTSMC: the FTSMC of eq. 21–24 with the one-step difference estimate of eq. 32
``z3(k) = −(e2(k) − e2(k−1))/h + ẍr(k−1) − (f + M⁻¹τ)(k−1)`` instead of the STO."""

from __future__ import annotations

from typing import Any

import numpy as np

from stoftsmc_base.config_schema import Section

from .. import dem_kernels as DK
from ..delay import SlidingLoop
from .sliding import SlidingModeLaw, fill_surface
from .sto_ftsmc import FtsmcGains


class Gains(Section):
    ftsmc: FtsmcGains


class DemFtsmc(SlidingModeLaw):
    name = "dem-ftsmc"
    group = "paper"
    Gains = Gains
    linear = SlidingLoop("ftsmc", estimator="dem")
    state = DK.STATE                  # the previous tick's e2, reference acceleration and f + M⁻¹τ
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

    @classmethod
    def warm_up(cls) -> None:
        DK.warm_up()

    def estimate(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, k: int) -> None:
        DK.dem_estimate(self.buf, self.own, q, q_ref, v_ref, k > 0)

    def update_estimate(self, drift: np.ndarray, a_ref: np.ndarray) -> None:
        DK.dem_store(self.buf, self.own, a_ref, drift)
