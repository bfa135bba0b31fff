"""STO-FTSMC, the paper's controller: super-twisting observer (eq. 12) + fast terminal
sliding surface (eq. 21) with the discrete reaching law s(k+1) = λ s(k) (eq. 22–24)."""

from __future__ import annotations

from typing import Any, ClassVar

from pydantic import field_validator

from stoftsmc_base.config_schema import Number, Section, Vector

from ..delay import SlidingLoop
from .search import EXPONENT, SURFACE_C1, Search
from .sliding import SlidingModeLaw, StoGains, check_c1, fill_observer, fill_surface


class FtsmcGains(Section):
    """Fast terminal surface ``s = e2 + c1 e1 + c2 sig^α(e1)`` (eq. 21); shared with DEM-FTSMC (Table 1)."""

    C1: Vector(0, lo_open=True)
    C2: Vector(0, lo_open=True)
    alpha: Number(0, 1, lo_open=True, hi_open=True)

    search: ClassVar[dict[str, Search]] = {"C1": SURFACE_C1, "alpha": EXPONENT}   # tune's search
    c1_below_1_over_h = field_validator("C1")(check_c1)


class Gains(Section):
    sto: StoGains
    ftsmc: FtsmcGains


class StoFtsmc(SlidingModeLaw):
    name = "sto-ftsmc"
    error_order = 3.0                   # Theorem 2, eq. 31 (α = 2/3)
    group = "paper"
    Gains = Gains
    linear = SlidingLoop("ftsmc")
    has_observer = True

    def set_gains(self, gains: Any) -> None:
        fill_surface(self.g, gains.ftsmc.C1, gains.ftsmc.C2, self.h)
        fill_observer(self.g, gains.sto, self.h)
        self.alpha = gains.ftsmc.alpha
