"""STO-LSMC: the same observer (eq. 12) with the linear surface s = e2 + c1 e1 (eq. 33–34)."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import field_validator

from stoftsmc_base.config_schema import Section, Vector

from ..delay import SlidingLoop
from .search import SURFACE_C1, Search
from .sliding import SlidingModeLaw, StoGains, check_c1, fill_observer, fill_surface


class LsmcGains(Section):
    """Linear surface gain (eq. 33); its own C1, the STO gains shared with STO-FTSMC (Table 1)."""

    C1: Vector(0, lo_open=True)

    search: ClassVar[dict[str, Search]] = {"C1": SURFACE_C1}   # tune's search
    c1_below_1_over_h = field_validator("C1")(check_c1)


class Gains(Section):
    sto: StoGains
    lsmc: LsmcGains


class StoLsmc(SlidingModeLaw):
    name = "sto-lsmc"
    error_order = 2.0                   # eq. 35
    group = "paper"
    Gains = Gains
    linear = SlidingLoop("lsmc")
    has_observer = True
    terminal = False

    def set_gains(self, gains: Any) -> None:
        fill_surface(self.g, gains.lsmc.C1, 0.0, self.h)
        fill_observer(self.g, gains.sto, self.h)
