"""Compile (or load from the cache) every kernel the daemon's loop can run, before it starts.

One call asks the control core's kernels, every registered law (:meth:`~.control.laws.law.Law.warm_up`:
a law added to the table brings its own), the safety checks and dead reckoning. [non-RT]
"""

from __future__ import annotations

from . import dead_reckoning, safety_kernels
from .control import law_kernels
from .control.laws import LAWS


def warm_up_all() -> None:
    law_kernels.warm_up()
    for law in LAWS.values():
        law.warm_up()
    safety_kernels.warm_up()
    dead_reckoning.warm_up()
