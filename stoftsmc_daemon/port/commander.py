"""[non-RT] Starting a motion: choose its first tick, plan it from the commanded state there, hand it over.

The loop samples the reference at tick k; the port's thread reads that k, picks ``k_start =
k + margin``, plans from ``LiveReference.commanded_at(k_start)`` and publishes. If planning
took so long that the loop sampled ``k_start`` already, or the loop refused the motion (it
sampled ``k_start`` between that check and the post, or an overrun skipped that tick), it
plans again with twice the margin. The loop therefore never adopts a
motion that does not start from the state it would have commanded at that tick.
"""

from __future__ import annotations

from collections.abc import Callable

from .handover import LiveReference
from .motion import Motion
from .protocol import OVERLOADED, REFUSED_IN_STATE, PortError

FIRST_MARGIN = 2        # ticks between the tick read and the motion's first tick
ATTEMPTS = 6            # margins 2, 4, ... 64 ticks


class Commander:
    def __init__(self, ref: LiveReference, running: Callable[[], bool]):
        self.ref, self.running = ref, running
        self._next_id = 1
        self.last_round_trip_ticks = 0    # ticks from the request's read tick to the motion's first tick

    def next_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def start(self, build: Callable[[tuple], Motion]) -> Motion:
        """Plan with ``build(start_state)`` and hand over; the adopted motion (ids and k_start set)."""
        ref, h = self.ref, self.ref.h
        margin = FIRST_MARGIN
        for _ in range(ATTEMPTS):
            if not self.running():
                raise PortError(REFUSED_IN_STATE, "motion refused: the loop is not running (stopping, stopped "
                                "or in fault)")
            k_read = ref.k
            if k_read < 0:
                raise PortError(REFUSED_IN_STATE, "motion refused: the loop has not started its first tick")
            k_start = k_read + margin
            plan = build(ref.commanded_at(k_start))
            if ref.k >= k_start:              # planning outlasted the margin: plan again further ahead
                margin *= 2
                continue
            m = plan.started(self._next_id, k_start, h)
            self._next_id += 1
            ref.slot.post(m)
            ok = ref.slot.answer(m.motion_id, timeout_s=(margin + 100) * h + 0.1)
            if ok is None:                    # the loop stopped sampling (a stop began): withdraw it
                ref.slot.item = None
                ok = ref.slot.answer(m.motion_id, timeout_s=2 * h)
            if ok:
                self.last_round_trip_ticks = k_start - k_read
                return m
            margin *= 2
        raise PortError(OVERLOADED, f"motion not handed over: the loop ran late {ATTEMPTS} times in a row")
