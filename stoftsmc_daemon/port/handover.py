"""The lock-free single-slot hand-over between the port's thread (one producer) and the loop (one consumer).

The producer builds a :class:`~.motion.Motion` completely (arrays allocated, limits checked),
then publishes it with one reference store into :attr:`HandOver.item`; its ``motion_id`` is
its sequence number. The loop, at the start of a RUN tick (:class:`LiveReference.sample`),
reads that one reference: when it holds an id it has not seen and the motion's ``k_start``
has come, it adopts the motion at that tick (continuous: the planner started it from the
commanded state at ``k_start``) or, if that tick has passed (an overrun skipped it), refuses
it; either way it answers with one int store (:attr:`taken` or :attr:`refused`). No lock,
no allocation, no waiting on the loop's side: the equivalent of ros2_control's
``RealtimeBuffer`` pointer swap, in Python's atomic reference stores. :class:`GainHandOver` is
the same for ``set_gains``: the tick applies a prepared gain switch at its start.
"""

from __future__ import annotations

import time

import numpy as np

from ..reference.kinds import Reference
from .motion import Motion


class _Slot:
    """The answer half of a slot: the loop stores the number it adopted (``taken``) or refused."""

    def __init__(self) -> None:
        self.taken = 0
        self.taken_tick = -1
        self.refused = 0

    def check(self, number: int) -> bool | None:
        """[producer] True if the loop adopted ``number``, False if it refused it, None: not answered yet."""
        if self.taken == number:
            return True
        if self.refused == number:
            return False
        return None

    def answer(self, number: int, timeout_s: float, poll_s: float = 0.0002) -> bool | None:
        """[producer] :meth:`check`, waiting up to ``timeout_s``; None on timeout."""
        end = time.monotonic() + timeout_s
        while (ok := self.check(number)) is None:
            if time.monotonic() > end:
                return None
            time.sleep(poll_s)
        return ok


class HandOver(_Slot):
    """item: the last motion published (or None); taken / refused: the last id the loop adopted / refused;
    taken_tick: the tick it adopted ``taken`` at."""

    def __init__(self) -> None:
        super().__init__()
        self.item: Motion | None = None

    def post(self, m: Motion) -> None:
        """[producer] Publish a fully built motion (one reference store)."""
        self.item = m


class GainHandOver(_Slot):
    """The gain switch's slot: the port posts a prepared :class:`~..control.gain_switch.GainSwitch`
    (one store of a ``(number, switch)`` pair); :meth:`take`, called by the tick at its start,
    applies it there (RUN) or refuses it (any other state), and answers with the number."""

    def __init__(self) -> None:
        super().__init__()
        self.item: tuple | None = None
        self._seen = 0
        self._posted = 0

    def post(self, switch) -> int:
        """[producer] Publish a prepared switch; its number (for :meth:`answer`)."""
        self._posted += 1
        self.item = (self._posted, switch)
        return self._posted

    def take(self, k: int, running: bool) -> None:
        """[RT] At the start of tick ``k``: a switch not seen yet is applied now if ``running``, else refused."""
        item = self.item
        if item is None or item[0] == self._seen:
            return
        self._seen = item[0]
        if running:
            item[1].apply()
            self.taken_tick = k
            self.taken = item[0]
        else:
            self.refused = item[0]


class LiveReference(Reference):
    """The daemon's reference with a command port: ``initial`` (the run's case, trajectory or hold)
    until the first motion handed over, then each adopted :class:`~.motion.Motion` in turn.

    :attr:`k` is the last tick sampled (the port plans from it); :attr:`active` the motion in force
    (None: ``initial``). Reads of both from the port's thread are single reference loads.
    """

    def __init__(self, initial: Reference, h: float):
        super().__init__(initial.q0)
        self.initial, self.h = initial, float(h)
        self._inv_h = 1.0 / self.h
        self.slot = HandOver()
        self.active: Motion | None = None
        self.k = -1
        self._seen = 0

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """[RT] The reference at ``t`` = k·h; at tick ``k_start`` of a published motion, that motion."""
        k = int(t * self._inv_h + 0.5)
        slot = self.slot
        m = slot.item
        if m is not None and m.motion_id != self._seen and k >= m.k_start:
            self._seen = m.motion_id
            if k == m.k_start:
                self.active = m
                slot.taken_tick = k
                slot.taken = m.motion_id
            else:
                slot.refused = m.motion_id
        act = self.active
        if act is None:
            self.initial.sample(t, q, v, a)
        else:
            act.sample(t - act.k_start * act.h, q, v, a)
        self.k = k

    def _row(self, t, q, v, a):
        self.sample(t, q, v, a)

    def commanded_at(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[non-RT] (q_ref, v_ref, a_ref) the loop will sample at tick ``k`` if nothing new is adopted first."""
        act = self.active
        if act is not None:
            return act.at_tick(k)
        n = self.n
        q, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
        self.initial.sample(k * self.h, q, v, a)
        return q, v, a
