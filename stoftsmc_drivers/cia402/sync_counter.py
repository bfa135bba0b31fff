"""The CiA 301 SYNC counter and the SYNC objects the master writes to each drive.

SYNC (COB-ID 0x080) carries one data byte, the counter, when 0x1019 (synchronous
counter overflow value) is 2-240: it runs 1, 2, ..., overflow, 1, ... Objects:

* 0x1006 communication cycle period (u32 µs): the SYNC interval, h.
* 0x1007 synchronous window length (u32 µs): how long after a SYNC its
  synchronous PDOs are valid; our drives also take it as the slack a late SYNC
  is given: a SYNC not in by 0x1006 + 0x1007 after the previous one is lost
  (a drive-side synchronisation error, EMCY, fault: :mod:`..sim.clock`).
* 0x1019 overflow value (u8): CiA 301 lets it change only while 0x1006 is 0,
  hence the write order of :func:`sync_writes`.

Our counter numbers *periods*, not SYNCs sent: the master advances it by the
periods elapsed since its last SYNC (1 normally, 1 + skipped ticks after an
overrun). A SYNC the master skipped still counts, so the drive side knows how
long it held its torque from the counter alone, without a clock (a real drive
measures the same gap with its own clock). A gap is unambiguous only below
``overflow`` periods; :func:`sync_writes` refuses a window that reaches it.
"""

from __future__ import annotations

from stoftsmc_base.errors import ConfigError

from .sdo_setup import SdoWrite

OD_COMM_CYCLE_PERIOD = 0x1006      # u32 µs
OD_SYNC_WINDOW = 0x1007            # u32 µs
OD_SYNC_OVERFLOW = 0x1019          # u8: 0 = no counter, 2-240 = counter 1..value
OVERFLOW = 240                     # the largest CiA 301 allows: the longest unambiguous gap


def advance(counter: int, periods: int, overflow: int = OVERFLOW) -> int:
    """The counter ``periods`` periods after ``counter`` (1..overflow; 0 = none sent yet -> 1 + periods - 1)."""
    if counter == 0:
        return (periods - 1) % overflow + 1
    return (counter - 1 + periods) % overflow + 1


def elapsed(previous: int, counter: int, overflow: int) -> int:
    """Periods from the SYNC with ``previous`` to the one with ``counter`` (1..overflow; 0 = same value)."""
    return (counter - previous) % overflow


def window_periods(h: float, window_us: int) -> int:
    """Most periods a SYNC may follow the previous one by: 1 + floor(window / h)."""
    return 1 + int(window_us // max(1, round(h * 1e6)))


def sync_writes(h: float, window_ms: float, overflow: int = OVERFLOW) -> list[SdoWrite]:
    """0x1006 off, 0x1019, 0x1007, 0x1006 = h: the order CiA 301 requires (0x1019 only while 0x1006 is 0)."""
    period_us = round(h * 1e6)
    window_us = round(window_ms * 1000)
    if window_periods(h, window_us) >= overflow:
        raise ConfigError(f"bus.cia402.sync_window_ms: expected below {(overflow - 1) * h * 1000:g} ms "
                          f"({overflow - 1} periods of h, the SYNC counter's range), got {window_ms:g}")
    return [
        SdoWrite(OD_COMM_CYCLE_PERIOD, 0, "I", 0, "communication cycle off while setting the counter"),
        SdoWrite(OD_SYNC_OVERFLOW, 0, "B", overflow, "SYNC counter overflow value"),
        SdoWrite(OD_SYNC_WINDOW, 0, "I", window_us, "synchronous window, us"),
        SdoWrite(OD_COMM_CYCLE_PERIOD, 0, "I", period_us, "communication cycle period, us"),
    ]
