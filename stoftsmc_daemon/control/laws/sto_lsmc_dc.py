"""STO-LSMC-DC: STO-LSMC (eq. 12 + 33–34) on the state predicted where the new torque acts,
the STO fed the acting torque (docs/delay-compensation.md eq. P1–P4; beyond the paper)."""

from __future__ import annotations

from typing import Any

from .compensated import CompensatedStoLaw, compensated_loop
from .sliding import fill_observer, fill_surface
from .sto_lsmc import Gains


class StoLsmcDc(CompensatedStoLaw):
    name = "sto-lsmc-dc"
    compensates = "sto-lsmc"
    Gains = Gains                       # the same keys as STO-LSMC (sto, lsmc)
    linear = compensated_loop("lsmc")
    terminal = False

    def set_gains(self, gains: Any) -> None:
        fill_surface(self.g, gains.lsmc.C1, 0.0, self.h)
        fill_observer(self.g, gains.sto, self.h)
