"""How ``stoftsmc tune`` searches a gain: declared by the gain section that owns it.

A gain section (``StoGains``, ``FtsmcGains``, …) lists in its ``search`` class attribute the
rules that differ from :data:`AROUND`; ``tune`` asks the section, never a law's or a key's name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Search:
    """One gain's search. ``kind``:

    - ``"value"``: one number per trial (a vector gain gets it on every joint) in ``[lo, hi]``,
      or ``[max/30, 10·max]`` of the starting set's values when ``lo``/``hi`` are None;
      ``hi_times_h``: the upper bound is this over h (a surface gain with ``h·C1 < 1``);
    - ``"scale"``: the starting set's per-joint values times one factor in ``[lo, hi]`` (the
      joints differ in size: a shoulder and a wrist want different gains).

    ``log``: sampled log-uniformly.
    """

    kind: str = "value"
    lo: float | None = None
    hi: float | None = None
    log: bool = True
    hi_times_h: float | None = None

    def bounds(self, start: Any, h: float) -> tuple[float, float]:
        """(low, high) of the trial parameter, given the starting value (scalar, vector or None)."""
        if self.kind == "scale":
            return float(self.lo if self.lo is not None else 0.2), float(self.hi if self.hi is not None else 5.0)
        ref = 0.0 if start is None else float(max(start)) if hasattr(start, "__len__") else float(start)
        lo = self.lo if self.lo is not None else ref / 30.0
        hi = self.hi_times_h / h if self.hi_times_h is not None else self.hi if self.hi is not None else ref * 10.0
        return float(lo), float(hi)


AROUND = Search()                                   # a value around the starting set's
SCALE = Search("scale", 0.2, 5.0)                   # per-joint shape kept, one factor searched
SURFACE_C1 = Search(lo=10.0, hi_times_h=0.9)       # eq. 21/33's C1, h·C1 < 1 (check_c1)
EXPONENT = Search(lo=0.5, hi=0.9, log=False)       # eq. 21's α in (0, 1), away from its ends


def rule(section: type, name: str) -> Search:
    """The search of gain ``name`` of a gain section class."""
    found: Search = dict(getattr(section, "search", {})).get(name, AROUND)
    return found
