"""A running law switched to another gain set at a tick boundary, with nothing allocated in the tick.

[non-RT] :class:`GainSwitch` ``(law, old, new)`` lets the law's own ``set_gains`` fill two
shadows of it, from one snapshot: one with the gain set in force, one with the new set. The
attributes whose values differ between them are all the switch changes: the law's gain rows
``g`` (the surface of eq. 21, the observer's L1..L4 of eq. 12, PD's Kp/Kd, ...), copied into
the live arrays in place, and scalars such as ``alpha`` (eq. 21), stored. [RT] :meth:`apply`
does just that. The law's state (observer z2, z3, the previous tick's rows, the torque last
output) is untouched, so the next tick computes the new gains' torque from the same state and
the output stage's torque-rate limit (``law_kernels.saturate``) bounds its step: bumpless up to
that limit. The daemon and ``replay --check`` build the same switch from the same gain sets.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np


def _same(a: Any, b: Any) -> bool:
    """Bit for bit the same value (arrays by their bytes, numbers by their exact repr)."""
    if a is b:
        return True
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return type(a) is type(b) and isinstance(a, (bool, int, float, str)) and repr(a) == repr(b)


def _shadow(law: Any) -> Any:
    """A shallow copy of ``law`` with copies of its arrays: its ``set_gains`` cannot write the live ones."""
    s = copy.copy(law)
    for name, value in vars(law).items():
        if isinstance(value, np.ndarray):
            setattr(s, name, value.copy())
    return s


class GainSwitch:
    """``law`` from gain set ``old`` (the one in force) to ``new``: prepared here, applied by :meth:`apply`."""

    def __init__(self, law: Any, old: Any, new: Any):
        snap = _shadow(law)             # one snapshot: the loop may be writing the live law's state meanwhile
        before, after = _shadow(snap), _shadow(snap)
        before.set_gains(old)
        after.set_gains(new)
        arrays: list[tuple[np.ndarray, np.ndarray]] = []
        scalars: list[tuple[str, Any]] = []
        for name, value in vars(after).items():
            if _same(value, vars(before).get(name)):
                continue
            live = getattr(law, name)
            if isinstance(value, np.ndarray) and isinstance(live, np.ndarray) and live.shape == value.shape:
                arrays.append((live, value))
            else:
                scalars.append((name, value))
        self.law, self.name, self.previous = law, new.name, old.name
        self._arrays: tuple[tuple[np.ndarray, np.ndarray], ...] = tuple(arrays)
        self._scalars: tuple[tuple[str, Any], ...] = tuple(scalars)

    @property
    def changes(self) -> list[str]:
        """The law's attributes the switch sets (``g`` and the scalars that differ)."""
        names = {id(v): k for k, v in vars(self.law).items()}
        return [names.get(id(live), "?") for live, _ in self._arrays] + [k for k, _ in self._scalars]

    def apply(self) -> None:
        """[RT] Copy the new gain rows into the law's own arrays and store its scalars (no allocation)."""
        for live, value in self._arrays:
            np.copyto(live, value)
        law = self.law
        for name, value in self._scalars:
            setattr(law, name, value)
