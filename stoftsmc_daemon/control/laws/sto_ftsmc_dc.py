"""STO-FTSMC-DC: STO-FTSMC (eq. 12 + 21–24) on the state predicted where the new torque acts,
the STO fed the acting torque (docs/delay-compensation.md eq. P1–P4; beyond the paper)."""

from __future__ import annotations

from typing import Any

from .compensated import CompensatedStoLaw, compensated_loop
from .sliding import fill_observer, fill_surface
from .sto_ftsmc import Gains


class StoFtsmcDc(CompensatedStoLaw):
    name = "sto-ftsmc-dc"
    compensates = "sto-ftsmc"
    Gains = Gains                       # the same keys as STO-FTSMC (sto, ftsmc)
    linear = compensated_loop("ftsmc")

    def set_gains(self, gains: Any) -> None:
        fill_surface(self.g, gains.ftsmc.C1, gains.ftsmc.C2, self.h)
        fill_observer(self.g, gains.sto, self.h)
        self.alpha = gains.ftsmc.alpha
