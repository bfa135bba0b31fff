"""The master's own heartbeat (0x700 + master_node_id): sent by ``sync()`` in the cyclic loop and
by a thread outside it, so start-up pauses longer than the drives' consumer time are covered.

The thread starts after the loop's real-time set-up (the master opens later): it would inherit the
loop's SCHED_FIFO priority and pinned CPU, so it goes where the helpers go (below the loop, off its CPU:
:mod:`stoftsmc_base.helper_sched`)."""

from __future__ import annotations

import logging
import time

from stoftsmc_base.errors import DriveError
from stoftsmc_base.helper_sched import leave_realtime_to_loop
from stoftsmc_base.threads import leave_signals_to_main

from .master_state import Cia402State

log = logging.getLogger(__name__)


class HeartbeatProducer(Cia402State):
    def _heartbeat_thread(self) -> None:
        leave_signals_to_main()
        leave_realtime_to_loop()
        while True:
            self._hb_idle.wait()                # blocked for the whole cyclic loop
            if self._hb_quit.is_set():
                return
            try:
                self._heartbeat_if_due(time.monotonic_ns())
            except DriveError as exc:           # the bus went away; close() follows
                log.debug("heartbeat thread: %s", exc)
                return
            self._hb_quit.wait(max(0.0, (self._hb_next_ns - time.monotonic_ns()) * 1e-9))

    def _heartbeat_if_due(self, now: int) -> None:
        """[RT-safe] The master's heartbeat (0x700 + master_node_id) on every channel, once per producer time."""
        with self._hb_lock:
            if now < self._hb_next_ns:
                return
            self._hb_next_ns = max(self._hb_next_ns + self._hb_period_ns, now)
        for b in self._bus_list:
            self._send(b, self._hb_msg)
