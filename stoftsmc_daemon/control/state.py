"""Named state rows: what the controller and each law declare, and the block a log carries.

The controller's common rows (velocity, errors, torque, limits, the estimator's z2/z3, the
previous position and torque...) are :data:`.law_kernels.COMMON`; a law declares its own rows in
:attr:`.laws.law.Law.state` and gets them as a separate ``(len(state), n)`` array, which its
kernels index with the law's own row constants. So a law with new state touches neither
:mod:`.law_kernels` nor another law.

Rows that persist from tick to tick are the controller state a log carries at each file start
(replay can then start a rotated series at any file): :func:`persistent_block`, the common
persistent rows then the law's, in declaration order.
"""

from __future__ import annotations

from typing import NamedTuple


class Row(NamedTuple):
    """One per-joint row of a state buffer."""

    name: str       # unique within the controller's block (common rows and the law's)
    unit: str       # of each joint's value, e.g. "rad/s", "N*m", "1"
    persists: bool  # True: carried from tick to tick (the log's resume state); False: this tick's work


def check_own(law: str, rows: tuple[Row, ...], common: tuple[Row, ...]) -> int:
    """The number of persistent rows of a law's own ``rows``; ValueError if a persistent row follows a
    working one (the log copies the persistent rows as one slice) or a name is taken."""
    persistent = sum(r.persists for r in rows)
    if any(not r.persists for r in rows[:persistent]):
        raise ValueError(f"control law {law}: its persistent state rows must come first, got "
                         f"{', '.join(r.name + ('' if r.persists else ' (working)') for r in rows)}")
    names = [r.name for r in common] + [r.name for r in rows]
    taken = sorted({n for n in names if names.count(n) > 1})
    if taken:
        raise ValueError(f"control law {law}: state row name {taken[0]!r} is taken (names: {', '.join(names)})")
    return persistent


def persistent_block(common: tuple[Row, ...], own: tuple[Row, ...]) -> tuple[Row, ...]:
    """The rows a log carries: the common persistent rows, then the law's."""
    return tuple(r for r in common if r.persists) + tuple(r for r in own if r.persists)
