"""Computed torque, ``τ = M (ẍr + Kd e2 + Kp e1) + nle``: the model-based conventional baseline."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stoftsmc_base.config_schema import Section, Vector

from .. import law_kernels as K
from ..delay import GainLoop
from .law import Law
from .search import SCALE, Search


class CtcGains(Section):
    Kp: Vector(0, lo_open=True)   # 1/s²
    Kd: Vector(0)                 # 1/s

    search: ClassVar[dict[str, Search]] = {"Kp": SCALE, "Kd": SCALE}   # tune's search


class Gains(Section):
    ctc: CtcGains


class ComputedTorque(Law):
    name = "computed-torque"
    group = "baseline"
    Gains = Gains
    linear = GainLoop("ctc", per_inertia=False)
    on_gap = "memoryless: the same law on this tick's state; rate limit over the elapsed time"
    on_stale = ("memoryless: runs on the dead-reckoned position and held velocity; nothing integrates them; "
                "its torque is held once the joint is blind past dead reckoning's horizon")

    def set_gains(self, gains: Any) -> None:
        self.g[K.KP] = gains.ctc.Kp
        self.g[K.KD] = gains.ctc.Kd

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        b, m = self.buf, self.model
        K.computed_torque_acceleration(b, self.g, q, q_ref, v_ref, a_ref)
        return K.torque_from_acceleration(b, m.mass_matrix(q), m.nle(q, self._v))
