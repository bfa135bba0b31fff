"""Drive-side time-keeping of the simulated drives: plant ticks from the SYNC counter, SYNC loss.

The simulated drive has no clock of its own for the arm: every SYNC carries the
CiA 301 counter (:mod:`.sync_counter`), which the master advances by the
periods elapsed, and :class:`SyncClock` turns it into the plant tick of that
SYNC. A counter jump of m means m periods passed since the previous SYNC; the
drive held its torque through the m − 1 periods without one, as a real arm
keeps moving under the torque its drives hold, so after a host stall the arm
is where a real one would be. Same counter sequence, same ticks: deterministic.

A SYNC later than 0x1006 + 0x1007 after the previous one (more than
:func:`~.sync_counter.window_periods` periods) is lost: a drive in Operation
Enabled signals a synchronisation error and faults (:func:`sync_lost`). The
code is CiA 301's 0x8100 "communication – generic" with the communication bit
(4) in the error register: CiA 301 has no code of its own for a SYNC timeout,
and CiA 301 drives (e.g. Novanta Summit, Lika) report it in this class.
A SYNC whose length does not match 0x1019 (1 byte with a counter, 0 without)
is CiA 301's 0x8240 "unexpected SYNC data length" (EMCY, no fault) and counts
one period.

Not modelled: a drive noticing the loss inside the gap (here it is seen when
the late SYNC arrives; the arm moved under the held torque until then), and the
master's silence with no SYNC at all (the heartbeat consumer covers that).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ..cia402.sync_counter import OD_COMM_CYCLE_PERIOD, OD_SYNC_OVERFLOW, OD_SYNC_WINDOW, elapsed, window_periods

EMCY_SYNC_LOST = 0x8100            # CiA 301 Table 21: communication - generic
EMCY_SYNC_LENGTH = 0x8240          # CiA 301 Table 21: unexpected SYNC data length
_SYNC_OVERFLOW_VALUES = (0,) + tuple(range(2, 241))   # CiA 301: 1 and 241-255 reserved


# Value restrictions the EDS cannot express, for the dictionary built from it (stoftsmc_drivers/sim/node.py).
SYNC_ALLOWED = {(OD_SYNC_OVERFLOW, 0): _SYNC_OVERFLOW_VALUES}


def check_sync_write(od: Any, index: int) -> int:
    """SDO abort code for a write CiA 301 forbids (0x1019 while 0x1006 is not 0), else 0."""
    if index == OD_SYNC_OVERFLOW and od[(OD_COMM_CYCLE_PERIOD, 0)].value != 0:
        return 0x08000022          # data cannot be transferred because of the present device state
    return 0


def sync_lost(od: Any, gap: int) -> bool:
    """True when a SYNC ``gap`` periods after the previous one is past the drive's window."""
    period_us = od[(OD_COMM_CYCLE_PERIOD, 0)].value
    return period_us > 0 and gap > window_periods(period_us * 1e-6, od[(OD_SYNC_WINDOW, 0)].value)


class SyncClock:
    """Plant tick of each channel's SYNCs from their counters (see the module docstring)."""

    def __init__(self, channels: Iterable[str]) -> None:
        self.tick = {ch: -1 for ch in channels}          # plant tick of the channel's last SYNC
        self._counter: dict[str, int | None] = {ch: None for ch in channels}

    def restart(self, ch: str) -> None:
        """The next SYNC on ``ch`` is one period after the last (NMT reset, set-up: the counter restarts)."""
        self._counter[ch] = None

    def on_sync(self, ch: str, data: bytes, overflow: int) -> tuple[int, int, bool]:
        """A SYNC with payload ``data`` on ``ch`` -> (its plant tick, periods since the last, length ok).

        ``overflow`` is the drives' 0x1019 (0: no counter, every SYNC one period).
        """
        ok = len(data) == (1 if overflow else 0)
        prev = self._counter[ch]
        if not overflow or not ok:
            gap = 1
            self._counter[ch] = None
        else:
            c = data[0]
            gap = 1 if prev is None else elapsed(prev, c, overflow)
            self._counter[ch] = c
        self.tick[ch] += gap
        return self.tick[ch], gap, ok
