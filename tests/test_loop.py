"""Tick scheduling: absolute deadlines, overrun skipping (never bursting), real-time set-up, sd_notify."""

from __future__ import annotations

import os
import socket
import struct
import threading
import time

import pytest

from stoftsmc_base import helper_sched
from stoftsmc_base.errors import ConfigError
from stoftsmc_base.helper_sched import leave_realtime_to_loop
from stoftsmc_daemon import loop
from stoftsmc_daemon.sdnotify import Notifier

MS = 1_000_000


def test_deadlines_are_absolute_and_do_not_drift():
    tk = loop.Ticker(2 * MS)
    tk.start()
    t0 = tk.t0_ns
    for _ in range(50):
        late = tk.wait()
        assert late >= 0                       # never woken before the deadline
        assert tk.deadline_ns == t0 + tk.k * 2 * MS
        work_end = time.monotonic_ns()
        tk.finish()
        assert tk.deadline_ns > work_end       # the next deadline is ahead: late ticks skipped, not bursted
    # every deadline on the t0 + k·period grid: executed and skipped ticks account for all of them
    assert tk.deadline_ns == t0 + (tk.ticks + tk.missed) * 2 * MS


def test_overrun_skips_ceil_of_lag_and_never_bursts():
    tk = loop.Ticker(2 * MS)
    tk.start()
    tk.wait()
    tk.finish()
    tk.wait()                                   # tick 1
    k_before, over_before, missed_before = tk.k, tk.overruns, tk.missed   # a noisy host may overrun tick 0
    time.sleep(0.0071)                          # 7.1 ms of work in a 2 ms period
    work_end = time.monotonic_ns()
    skipped = tk.finish()
    # work ended ~5.1 ms after tick 2's deadline (lag ~5.1 ms + wake latency) -> skip >= 3
    assert skipped >= 3
    assert tk.k == k_before + 1 + skipped
    assert tk.overruns == over_before + 1 and tk.missed == missed_before + skipped and tk.consecutive_overruns >= 1
    assert tk.deadline_ns > work_end            # next deadline is not in the past
    k_next = tk.k
    tk.wait()
    assert tk.k == k_next                       # the next tick run is the first one ahead: no burst of late ticks
    if tk.finish() == 0:                        # a tick that ended in time resets the count (a loaded host
        assert tk.consecutive_overruns == 0     # may overrun this one too: then the count goes on)
    else:
        assert tk.consecutive_overruns == 2


def test_ceil_arithmetic_exact_multiple():
    tk = loop.Ticker(MS)
    tk.start(time.monotonic_ns() - 10 * MS)     # tick 0 was due 10 ms ago
    tk.wait()                                   # returns at once
    assert tk.late_ns >= 10 * MS
    work_end = time.monotonic_ns()
    skipped = tk.finish()
    assert tk.deadline_ns > work_end and skipped >= 10     # due 10 ms ago, period 1 ms: 10 deadlines passed


def test_wait_survives_signals():
    """A signal (SIGTERM in the daemon) interrupts clock_nanosleep: wait() sleeps on to the deadline."""
    import signal

    hits = []
    old = signal.signal(signal.SIGALRM, lambda *a: hits.append(1))
    try:
        tk = loop.Ticker(40 * MS)
        tk.start()
        signal.setitimer(signal.ITIMER_REAL, 0.01)
        assert tk.wait() >= 0
        assert time.monotonic_ns() >= tk.deadline_ns
        assert hits == [1]
    finally:
        signal.signal(signal.SIGALRM, old)


def test_setup_realtime_warns_instead_of_raising(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    warnings = loop.setup_realtime(priority=50, cpus={0}, lock_memory=False)
    assert len(warnings) == 2
    assert "SCHED_FIFO" in warnings[0] and "affinity" in warnings[1]


@pytest.mark.parametrize("helper, loop_priority", [(50, 50), (60, 50), (1, 1)])
def test_a_helper_priority_not_below_the_loops_is_a_config_error_naming_the_field(monkeypatch, helper,
                                                                                  loop_priority):
    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: calls.append(a))
    with pytest.raises(ConfigError) as err:
        loop.setup_realtime(loop_priority, None, False, helper_priority=helper)
    assert str(err.value) == (f"realtime.helper_priority: expected below the loop's SCHED_FIFO priority "
                              f"{loop_priority} (--rt-priority), got {helper}")
    assert calls == []                                  # refused before any policy changed


def test_without_a_realtime_loop_any_helper_priority_is_accepted_and_helpers_stay_normal():
    loop.check_helper_priority(1, 50)
    loop.check_helper_priority(98, 0)                   # --rt-priority 0: nothing runs real-time
    assert loop.setup_realtime(0, None, False, helper_priority=5) == []
    assert _policy_of_a_helper() == os.SCHED_OTHER


def _policy_of_a_helper() -> int:
    """The policy a thread calling leave_realtime_to_loop ends at (the pytest process stays as it was)."""
    out = []

    def run():
        leave_realtime_to_loop()
        out.append(os.sched_getscheduler(0))
        leave_realtime_to_loop(0)
    t = threading.Thread(target=run)
    t.start()
    t.join()
    return out[0]


def test_where_real_time_is_refused_helpers_stay_at_normal_policy_quietly(monkeypatch):
    """The loop's SCHED_FIFO refused (no privilege): one warning, the loop's; the helpers run at normal
    policy, as before the field, and a helper refused its own SCHED_FIFO falls back to normal policy."""
    real, refused_in = os.sched_setscheduler, {threading.main_thread().ident}    # the loop's thread

    def refuse_fifo(pid, policy, param):
        if policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO and (refused_in is None
                                                                   or threading.get_ident() in refused_in):
            raise PermissionError(1, "Operation not permitted")
        real(pid, policy, param)

    monkeypatch.setattr(os, "sched_setscheduler", refuse_fifo)
    warnings = loop.setup_realtime(50, None, False, helper_priority=1)
    assert len(warnings) == 1 and warnings[0].startswith("SCHED_FIFO priority 50 refused")
    assert _policy_of_a_helper() == os.SCHED_OTHER      # not asked for (here it would have been granted)
    monkeypatch.setattr(helper_sched, "_PRIORITY", 1)   # as if the loop's was granted, the helper's refused
    refused_in = None
    assert _policy_of_a_helper() == os.SCHED_OTHER


def test_freeze_gc_round_trip():
    import gc

    loop.freeze_gc()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    finally:
        loop.thaw_gc()
    assert gc.isenabled()


@pytest.mark.parametrize("abstract", [True, False])
def test_sdnotify_datagrams(tmp_path, abstract):
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if abstract:
        name = f"stoftsmc-test-{os.getpid()}"
        sock.bind("\0" + name)
        env = {"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "400000"}
    else:
        path = str(tmp_path / "notify")
        sock.bind(path)
        env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000", "WATCHDOG_PID": str(os.getpid())}
    sock.settimeout(1.0)
    n = Notifier(env)
    try:
        assert n.enabled and n.watchdog_ns == 400 * MS
        n.ready("tracking")
        assert sock.recv(100) == b"READY=1\nSTATUS=tracking"
        now = time.monotonic_ns()
        n.watchdog(now)
        n.watchdog(now + 50 * MS)            # not due yet (every WATCHDOG_USEC/4)
        n.watchdog(now + 100 * MS)
        n.stopping()
        got = [sock.recv(100) for _ in range(3)]
        # the shut-down after the loop pets nothing: one last pet and 30 s for it
        assert got == [b"WATCHDOG=1", b"WATCHDOG=1", b"STOPPING=1\nWATCHDOG=1\nWATCHDOG_USEC=30000000"]
        assert Notifier({"NOTIFY_SOCKET": env["NOTIFY_SOCKET"]}).stopping() and sock.recv(100) == b"STOPPING=1"
    finally:
        n.close()
        sock.close()


def test_sdnotify_absent_is_noop():
    n = Notifier({})
    assert not n.enabled and not n.ready() and n.watchdog_ns == 0
    n.watchdog(0)
    assert Notifier({"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "1000", "WATCHDOG_PID": "1"}).watchdog_ns == 0


def test_cpu_latency_request_writes_an_int32_and_holds_the_file_open(tmp_path):
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    fd, warning = loop.hold_cpu_latency(0, str(path))
    try:
        assert warning is None and fd is not None
        assert path.read_bytes() == struct.pack("i", 0)       # what the kernel's PM QoS file reads
    finally:
        os.close(fd)


def test_cpu_latency_request_refused_is_a_warning_not_an_error(tmp_path):
    fd, warning = loop.hold_cpu_latency(0, str(tmp_path / "missing"))
    assert fd is None
    assert warning.startswith(f"PM QoS request {tmp_path / 'missing'} = 0 us refused (No such file or directory)")
