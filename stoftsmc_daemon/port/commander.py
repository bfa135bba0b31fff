"""[non-RT] Starting a motion: choose its first tick, plan it from the commanded state there, hand it over.

The loop samples the reference at tick k; the port's thread reads that k, picks ``k_start =
k + margin``, plans from ``LiveReference.commanded_at(k_start)`` and publishes. If planning
took so long that the loop sampled ``k_start`` already, or the loop refused the motion (it
sampled ``k_start`` between that check and the post, or an overrun skipped that tick), it
plans again with twice the margin. The loop therefore never adopts a
motion that does not start from the state it would have commanded at that tick.

The hand-over takes the loop a tick or two to answer. :meth:`Commander.begin` returns a
:class:`Pending` that the port's thread polls between its other clients' requests (a ``state``
request waited behind each ``stream`` setpoint's hand-over: 1.7 ms median, the state round trip's
p99); :meth:`Commander.start` waits for it. One motion is handed over at a time: the next one
plans from the commanded state once the loop has answered the previous.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Generator

from .handover import LiveReference
from .motion import Motion
from .protocol import OVERLOADED, REFUSED_IN_STATE, PortError

FIRST_MARGIN = 2        # ticks between the tick read and the motion's first tick
ATTEMPTS = 6            # margins 2, 4, ... 64 ticks


class Pending:
    """A motion being handed over: :meth:`poll` advances it without waiting; :attr:`done` once the
    loop adopted it (:attr:`motion`) or it failed (:attr:`error`)."""

    def __init__(self, steps: Generator[None, None, Motion]):
        self._steps = steps
        self.done = False
        self.motion: Motion | None = None
        self.error: PortError | None = None

    def poll(self) -> Motion | None:
        """[non-RT] The adopted motion, or None while the loop has not answered; raises the PortError."""
        if not self.done:
            try:
                next(self._steps)
            except StopIteration as stop:
                self.done, self.motion = True, stop.value
            except PortError as exc:
                self.done, self.error = True, exc
        if self.error is not None:
            raise self.error
        return self.motion


class Commander:
    def __init__(self, ref: LiveReference, running: Callable[[], bool]):
        self.ref, self.running = ref, running
        self._next_id = 1
        self.last_round_trip_ticks = 0    # ticks from the request's read tick to the motion's first tick
        self.pending: Pending | None = None   # the motion being handed over, if any

    def next_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def busy(self) -> bool:
        """[non-RT] A motion is being handed over; advances it (its own request's poll may be gone with
        its client)."""
        pend = self.pending
        if pend is None or pend.done:
            return False
        with contextlib.suppress(PortError):   # its error goes to its own request, if still there
            pend.poll()
        return not pend.done

    def begin(self, build: Callable[[tuple], Motion]) -> Pending:
        """Plan with ``build(start_state)`` and post; poll the result. Only when :meth:`busy` is False."""
        assert not self.busy(), "one motion is handed over at a time"
        self.pending = Pending(self._steps(build))
        return self.pending

    def start(self, build: Callable[[tuple], Motion], poll_s: float = 0.0002) -> Motion:
        """Plan with ``build(start_state)`` and hand over, waiting for the loop (after the motion in flight)."""
        while self.busy():
            time.sleep(poll_s)
        pend = self.begin(build)
        while (m := pend.poll()) is None:
            time.sleep(poll_s)
        return m

    def _steps(self, build: Callable[[tuple], Motion]) -> Generator[None, None, Motion]:
        """The hand-over: yields while the loop has not answered; returns the adopted motion."""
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
            end = time.monotonic() + (margin + 100) * h + 0.1
            while (ok := ref.slot.check(m.motion_id)) is None and time.monotonic() <= end:
                yield
            if ok is None:                    # the loop stopped sampling (a stop began): withdraw it
                ref.slot.item = None
                end = time.monotonic() + 2 * h
                while (ok := ref.slot.check(m.motion_id)) is None and time.monotonic() <= end:
                    yield
            if ok:
                self.last_round_trip_ticks = k_start - k_read
                return m
            margin *= 2
        raise PortError(OVERLOADED, f"motion not handed over: the loop ran late {ATTEMPTS} times in a row")
