"""The control-law table: every law the product knows, by its config name.

Config validation (``controller.law``, the gain-set keys), the CLI's
``--controller`` choices, ``compare`` (groups "paper", "compensated" and "baseline", and the
pairs of ``--seeds``), the run-config message and ``replay --check`` all read :data:`LAWS`.

Adding a law: write ``laws/<name>.py`` with a :class:`~.law.Law` subclass
(``name``, ``group``, ``Gains``, ``set_gains``, ``step``; ``on_gap`` and ``on_stale``, what it
does on ticks after skipped ones and on stale feedback, with ``coast`` if it has an estimator
to carry; kernels in ``..kernels``) and add the class to the tuple below. tests/test_bursts.py
runs every law of the table through bursts of stale and skipped ticks. Code outside the package
(a test, a plug-in) can call :func:`register` instead.
"""

from __future__ import annotations

from typing import Any

from stoftsmc_base.errors import ConfigError

from ..law_kernels import COMMON
from ..state import check_own
from .computed_torque import ComputedTorque
from .dem_ftsmc import DemFtsmc
from .law import Law
from .pd_gravity import PdGravity
from .sto_ftsmc import StoFtsmc
from .sto_ftsmc_dc import StoFtsmcDc
from .sto_ftsmc_ej import StoFtsmcEj
from .sto_ftsmc_ej_motor import StoFtsmcEjMotor
from .sto_lsmc import StoLsmc
from .sto_lsmc_dc import StoLsmcDc

LAWS: dict[str, type[Law]] = {law.name: law for law in (StoFtsmc, StoLsmc, DemFtsmc, StoFtsmcDc, StoLsmcDc,
                                                         StoFtsmcEj, StoFtsmcEjMotor, PdGravity, ComputedTorque)}


def register(law: type[Law]) -> type[Law]:
    """Add ``law`` to the table (usable as a class decorator); a name already taken, or a state
    declaration the controller cannot lay out (:func:`..state.check_own`), is an error."""
    if law.name in LAWS and LAWS[law.name] is not law:
        raise ValueError(f"control law {law.name!r} is already registered ({LAWS[law.name].__module__})")
    check_own(law.name, law.state, COMMON)
    LAWS[law.name] = law
    return law


def unregister(name: str) -> None:
    LAWS.pop(name, None)


def law_class(name: str) -> type[Law]:
    try:
        return LAWS[name]
    except KeyError:
        raise ConfigError(f"controller.law: expected one of {', '.join(LAWS)}, got {name!r}") from None


def law_names(*groups: str) -> tuple[str, ...]:
    """Names in table order, only those of ``groups`` if given."""
    return tuple(n for n, law in LAWS.items() if not groups or law.group in groups)


def compared_laws(every: bool = False) -> tuple[str, ...]:
    """The paper's controllers, the delay-compensated ones, then the conventional baselines (table
    order within each group): what ``tune --law all`` tunes. ``every``: then the rest of the table
    (group "other", e.g. sto-ftsmc-ej-motor), what ``compare`` runs, each law on the feedback it declares."""
    named = law_names("paper") + law_names("compensated") + law_names("baseline")
    return named + tuple(n for n in law_names() if n not in named) if every else named


def compared_pairs() -> tuple[tuple[str, str], ...]:
    """What ``compare --seeds`` compares pairwise: the paper's laws with each other (its Table 2
    order), each compensated law with the paper law it builds on, then those compensated laws
    with each other."""
    def pairwise(names: tuple[str, ...] | list[str]) -> list[tuple[str, str]]:
        return [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]

    built_on = [n for n in law_names("compensated") if LAWS[n].compensates in LAWS]
    return tuple(pairwise(law_names("paper")) + [(n, str(LAWS[n].compensates)) for n in built_on]
                 + pairwise(built_on))


def linear_loops() -> dict[str, Any]:
    """Every registered law's linear closed loop (``Law.linear``, None if it has none), for
    :func:`..delay.delay_report`."""
    return {n: law.linear for n, law in LAWS.items()}


def observer_laws() -> tuple[str, ...]:
    return tuple(n for n, law in LAWS.items() if law.has_observer)


__all__ = ["LAWS", "Law", "compared_laws", "compared_pairs", "law_class", "law_names", "linear_loops", "observer_laws",
           "register", "unregister"]
