"""PD + gravity compensation, ``τ = Kp e1 + Kd e2 + g(q)``: the introduction's conventional baseline."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stoftsmc_base.config_schema import Section, Vector

from .. import law_kernels as K
from ..delay import GainLoop
from .law import Law
from .search import SCALE, Search


class PdGains(Section):
    Kp: Vector(0, lo_open=True)   # N·m/rad
    Kd: Vector(0)                 # N·m·s/rad

    search: ClassVar[dict[str, Search]] = {"Kp": SCALE, "Kd": SCALE}   # tune's search


class Gains(Section):
    pd: PdGains


class PdGravity(Law):
    name = "pd-gravity"
    group = "baseline"
    Gains = Gains
    linear = GainLoop("pd", per_inertia=True)
    on_gap = "memoryless: the same law on this tick's state; rate limit over the elapsed time"
    on_stale = ("memoryless: runs on the dead-reckoned position and held velocity; nothing integrates them; "
                "its torque is held once the joint is blind past dead reckoning's horizon")

    def set_gains(self, gains: Any) -> None:
        self.g[K.KP] = gains.pd.Kp
        self.g[K.KD] = gains.pd.Kd

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        return K.pd_gravity_torque(self.buf, self.g, q, q_ref, v_ref, self.model.gravity(q))
