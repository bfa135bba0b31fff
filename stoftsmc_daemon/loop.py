"""Tick scheduling for the 1 kHz loop: absolute deadlines, overrun accounting, real-time set-up.

The loop owns timing and order only (ros2_control's ``ros2_control_node``):
it wakes at absolute deadlines ``t0 + k·period`` on ``CLOCK_MONOTONIC`` with
``clock_nanosleep(TIMER_ABSTIME)`` (no drift, unlike ``sleep(dt - elapsed)``),
and when a tick's work ends after the next deadline it *skips* the missed
ticks, ``ceil(lag / period)`` of them, instead of bursting to catch up: a
burst would hand the drives several setpoints computed for times already
past. The tick index ``k`` therefore jumps over skipped ticks, and ``t = k·h``
stays wall-clock time since start.

Methods marked **[RT]** allocate nothing beyond small Python ints.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import os
import struct
import time

from stoftsmc_base.errors import ConfigError
from stoftsmc_base.helper_sched import place_helpers

from .memlock import lock_touched

CLOCK_MONOTONIC = 1      # <linux/time.h>
TIMER_ABSTIME = 1        # <time.h>
RT_PRIORITY = 50         # ros2_control's default SCHED_FIFO priority
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"   # the kernel's PM QoS interface for CPU wake-up latency


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_libc = ctypes.CDLL(None, use_errno=True)
_clock_nanosleep = _libc.clock_nanosleep
_clock_nanosleep.argtypes = (ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p)
_clock_nanosleep.restype = ctypes.c_int


class Ticker:
    """Absolute-deadline tick source with period ``period_ns`` (ns) on CLOCK_MONOTONIC.

    Use::

        tk = Ticker(period_ns); tk.start()
        while True:
            tk.wait()            # sleeps until deadline of tick tk.k; sets tk.wake_ns, tk.late_ns
            ... read -> update -> write ...
            tk.finish()          # overrun accounting; advances tk.k (by > 1 after an overrun)

    Counters: ``ticks`` (executed), ``overruns`` (ticks whose work ended after the next
    deadline), ``missed`` (ticks skipped), ``consecutive_overruns``.
    ``time.monotonic_ns()`` reads the same clock as ``clock_nanosleep(CLOCK_MONOTONIC)``.
    """

    def __init__(self, period_ns: int):
        if period_ns <= 0:
            raise ValueError(f"period_ns: expected > 0, got {period_ns}")
        self.period_ns = int(period_ns)
        self.t0_ns = 0
        self.k = 0                 # index of the tick being (or about to be) run
        self.deadline_ns = 0       # absolute wake-up time of tick k
        self.wake_ns = 0           # when wait() returned
        self.late_ns = 0           # wake_ns - deadline_ns
        self.ticks = 0
        self.overruns = 0
        self.missed = 0
        self.consecutive_overruns = 0
        self.last_overrun = False  # the tick just finished overran
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)

    def start(self, t0_ns: int | None = None) -> None:
        """[non-RT] Tick 0 is due at ``t0_ns`` (default: one period from now)."""
        self.t0_ns = time.monotonic_ns() + self.period_ns if t0_ns is None else int(t0_ns)
        self.k = 0
        self.deadline_ns = self.t0_ns

    def wait(self) -> int:
        """[RT] Sleep until tick ``k``'s deadline (returns at once if it is past); returns ``late_ns``."""
        d = self.deadline_ns
        ts = self._ts
        ts.tv_sec, ts.tv_nsec = divmod(d, 1_000_000_000)
        while True:
            rc = _clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, self._ts_ref, None)
            if rc != errno.EINTR:  # a signal (SIGTERM) interrupts the sleep: sleep again, the handler ran
                break
        now = time.monotonic_ns()
        self.wake_ns = now
        self.late_ns = now - d
        return self.late_ns

    def finish(self) -> int:
        """[RT] End tick ``k``: advance to the next deadline not yet past; returns ticks skipped (0 normally).

        An overrun is work ending after the next deadline; then ``ceil(lag / period)``
        ticks are skipped (ros2_control), never run late in a burst.
        """
        self.ticks += 1
        nxt = self.deadline_ns + self.period_ns
        now = time.monotonic_ns()
        skip = 0
        if now > nxt:
            p = self.period_ns
            skip = -((nxt - now) // p)       # ceil((now - nxt) / p) without floats
            self.overruns += 1
            self.missed += skip
            self.consecutive_overruns += 1
            self.last_overrun = True
        else:
            self.consecutive_overruns = 0
            self.last_overrun = False
        self.k += 1 + skip
        self.deadline_ns = nxt + skip * self.period_ns
        return skip


def check_helper_priority(helper_priority: int, priority: int, source: str = "") -> None:
    """``realtime.helper_priority`` below the loop's SCHED_FIFO ``priority`` (0: no real-time loop, any
    value: the helpers then stay at normal policy too). At the loop's priority or above, a busy helper
    would keep the loop off a shared CPU. ``source``: the config file, named first in the error."""
    if priority > 0 and helper_priority >= priority:
        where = f"{source}: " if source else ""
        raise ConfigError(f"{where}realtime.helper_priority: expected below the loop's SCHED_FIFO priority "
                          f"{priority} (--rt-priority), got {helper_priority}")


def setup_realtime(priority: int = RT_PRIORITY, cpus: set[int] | None = None,
                   lock_memory: bool = True, helper_priority: int = 0) -> list[str]:
    """[non-RT] Try SCHED_FIFO ``priority`` (0 = leave the policy alone), CPU affinity, memory locking.

    Never raises for lack of permission: returns one warning line per step that
    was refused (the caller logs them), so the daemon still runs on a laptop. A ``helper_priority`` not
    below ``priority`` raises ConfigError before anything changes.
    Records where helper threads go (:mod:`stoftsmc_base.helper_sched`): off the loop's pinned CPU,
    at SCHED_FIFO ``helper_priority`` (below ``priority``: :func:`check_helper_priority`) when the
    loop's own SCHED_FIFO was granted, else at normal policy, quietly: the loop's warning says it.
    """
    check_helper_priority(helper_priority, priority)
    warnings = []
    process_cpus, pinned = os.sched_getaffinity(0), None
    fifo = False
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            fifo = True
        except (PermissionError, OSError) as exc:
            warnings.append(f"SCHED_FIFO priority {priority} refused ({exc.strerror or exc}); "
                            "running at normal priority: expect ms-level wake-up jitter")
    if cpus:
        try:
            os.sched_setaffinity(0, cpus)
            pinned = set(cpus)
        except (PermissionError, OSError, ValueError) as exc:
            warnings.append(f"CPU affinity {sorted(cpus)} refused ({getattr(exc, 'strerror', None) or exc})")
    place_helpers(process_cpus, pinned, helper_priority if fifo else 0)
    if lock_memory:
        # the pages touched so far and later mappings' pages as touched (memlock), so call this after the
        # warm-up; locking every mapping marked 1.1 GB locked (VmLck) in the daemon. The daemon itself
        # locks later, after its last warm-up, with memlock directly.
        warnings.extend(lock_touched())
    return warnings


def hold_cpu_latency(us: int, path: str = CPU_DMA_LATENCY) -> tuple[int | None, str | None]:
    """[non-RT] PM QoS: keep every CPU's idle-state exit latency at most ``us`` µs while the returned fd is open.

    An idle CPU in a deep state (C-states; in a VM, a halted vCPU) takes tens of µs to ms to
    wake for the loop, the drives' answer or a frame; the request keeps idle CPUs in shallow
    states (``us`` = 0: polling). Cyclictest makes the same request by default. Never raises:
    returns (None, warning) when refused (the file is root's; the systemd unit runs as root).
    """
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return None, f"PM QoS request {path} = {us} us refused ({exc.strerror}); idle CPUs may wake slowly"
    try:
        os.write(fd, struct.pack("i", int(us)))      # a native int32: the latency in µs
    except OSError as exc:
        os.close(fd)
        return None, f"PM QoS request {path} = {us} us refused ({exc.strerror}); idle CPUs may wake slowly"
    return fd, None


def freeze_gc() -> None:
    """[non-RT] After start-up: move every object to the permanent generation and stop the collector.

    The loop allocates almost nothing, so without the collector memory stays flat; a
    collection pass over the tens of thousands of start-up objects would cost ms.
    """
    gc.collect()
    gc.freeze()
    gc.disable()


def thaw_gc() -> None:
    """[non-RT] Undo :func:`freeze_gc` after the loop (shut-down allocates freely)."""
    gc.unfreeze()
    gc.enable()
