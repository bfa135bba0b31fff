"""A helper thread's own CPU share, capped over a window: what a flood can take at real-time priority.

A helper at SCHED_FIFO (``realtime.helper_priority``) is never preempted by a normal process, and the
kernel's real-time throttling is often off (``sched_rt_runtime_us`` equal to its period): a client
that keeps the command port busy (16 connections streaming, a storm of connection attempts) would
keep the log writer and every other normal process off that CPU. :class:`DutyCap` reads the thread's
CPU time since its window began; past ``share`` of the window it sleeps until that CPU time is
``share`` of the wall time passed, then starts a new window. Over any window the thread's duty is at
most ``share``, plus one step of its work between two checks.

Defaults, 25 % of 1 s: a flood holds a CPU from the normal processes for at most 250 ms at a time and
leaves them three quarters of each second (the log writer's ring holds ~8 s of records). The budget is
far above one request's planning with the planner warm (the daemon warms it before the port opens) and
above the port's ordinary bursts: beside ``bench/port_bench.py``'s clients the thread's CPU share is
10-17 % on average but over 25 % in some 100 ms windows (a 100 ms window made it sleep 5 and 22 times in
two bench runs, 0 with 1 s in two more); with 20 ms, the cold first ``move_to`` of the unit tests (7.7 ms of CPU)
made it sleep 10 ms.
"""

from __future__ import annotations

import time
from collections.abc import Callable

SHARE = 0.25                 # of the window, the most CPU time the thread may use
WINDOW_NS = 1_000_000_000    # 1 s


class DutyCap:
    """``check()`` between bounded steps of a thread's work, in that thread (its CPU clock is the
    calling thread's). ``sleep``: the thread's stop event's ``wait``, so that a stop is not held by a
    throttled thread; ``clock``, ``cpu`` and ``sleep`` are injected by tests.

    Counters: ``throttled`` (times the thread was made to sleep), ``slept_ns``.
    """

    def __init__(self, share: float = SHARE, window_ns: int = WINDOW_NS, *,
                 clock: Callable[[], int] = time.monotonic_ns, cpu: Callable[[], int] = time.thread_time_ns,
                 sleep: Callable[[float], object] = time.sleep):
        if not 0.0 < share <= 1.0:
            raise ValueError(f"share: expected 0 < share <= 1, got {share!r}")
        if window_ns <= 0:
            raise ValueError(f"window_ns: expected > 0, got {window_ns!r}")
        self.share, self.window_ns = float(share), int(window_ns)
        self.budget_ns = round(self.share * self.window_ns)
        self.clock, self.cpu, self.sleep = clock, cpu, sleep
        self.throttled = 0
        self.slept_ns = 0
        self._t0: int | None = None      # the window's start (None: the first check starts one)
        self._c0 = 0                     # the thread's CPU time then

    def check(self) -> None:
        """[non-RT] Sleep if the thread used more than its share of the window so far; a new window past it."""
        now = self.clock()
        if self._t0 is None:
            self._t0, self._c0 = now, self.cpu()
            return
        used = self.cpu() - self._c0
        if used > self.budget_ns:
            wait = round(used / self.share) - (now - self._t0)     # until used is share of the time passed
            if wait > 0:
                self.throttled += 1
                self.slept_ns += wait
                self.sleep(wait / 1e9)
            self._t0, self._c0 = self.clock(), self.cpu()
        elif now - self._t0 >= self.window_ns:
            self._t0, self._c0 = now, self.cpu()
