"""Are this host's stalls periodic? Late wake-ups of a 1 kHz loop, by phase within a period.

Without ``--log``: one process per CPU, each pinned, SCHED_FIFO 50, sleeping to absolute 1 ms
deadlines (:class:`stoftsmc_daemon.loop.Ticker`, the daemon's own) for ``--seconds`` s while
the parent holds the daemon's PM QoS request. Per CPU it prints the wake-ups later than
``--late-ms``, median / p99 / max lateness, and where those late wake-ups fall modulo
``--period-ms`` of CLOCK_MONOTONIC: the busiest ``--band-ms`` band and its share. Late wake-ups
in the same band on every CPU mean the whole VM stops in step with a period of the host's.

With ``--log FILE...`` (a daemon log): the same for its stale and skipped ticks, by tick index
modulo the period (tick 0's phase is arbitrary, so only the concentration means something).
Asserts nothing; needs root for SCHED_FIFO (without it the figures are a normal process's).

    python bench/stall_phase.py [--seconds 20] [--period-ms 100] [--late-ms 0.3]
    python bench/stall_phase.py --log demo-output/run-*.mcap
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time

import numpy as np

from stoftsmc_daemon.loop import Ticker, hold_cpu_latency, setup_realtime

H_NS = 1_000_000


def _late_wakeups(cpu: int, ticks: int) -> tuple[np.ndarray, int]:
    """(lateness ns per tick, t0_ns) of a 1 kHz Ticker on ``cpu``."""
    for w in setup_realtime(50, {cpu}):
        print(f"cpu {cpu}: warning: {w}", flush=True)
    late = np.zeros(ticks, dtype=np.int64)
    tk = Ticker(H_NS)
    tk.start((time.monotonic_ns() // H_NS + 10) * H_NS)      # on a whole ms: phases read as ms
    for k in range(ticks):
        late[k] = tk.wait()
        tk.finish()
    return late, tk.t0_ns


def _band(phase_ms: np.ndarray, period: int, band: int) -> tuple[int, float]:
    """(start of the busiest ``band``-wide window modulo ``period``, its share of all entries)."""
    if len(phase_ms) == 0:
        return 0, 0.0
    hist = np.bincount(phase_ms % period, minlength=period)
    window = np.convolve(np.concatenate([hist, hist[:band - 1]]), np.ones(band, dtype=int), "valid")[:period]
    start = int(np.argmax(window))
    return start, float(window[start]) / len(phase_ms)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--period-ms", type=int, default=100)
    ap.add_argument("--band-ms", type=int, default=10)
    ap.add_argument("--late-ms", type=float, default=0.3)
    ap.add_argument("--log", nargs="+", metavar="FILE", help="a daemon log: its stale and skipped ticks instead")
    a = ap.parse_args()
    if a.log:
        from stoftsmc_daemon.log import read_log
        from stoftsmc_daemon.tick_report import not_on_time, tick_report

        c = read_log(a.log).cycles
        bad = not_on_time(c)
        start, share = _band(bad, a.period_ms, a.band_ms)
        print(f"{len(bad)} ticks stale, skipped or after an overrun of {tick_report(c).span}; "
              f"{share:.0%} of them in ticks {start}..{(start + a.band_ms - 1) % a.period_ms} modulo {a.period_ms}")
        return
    cpus = sorted(os.sched_getaffinity(0))
    fd, warning = hold_cpu_latency(0)
    if warning:
        print(f"warning: {warning}")
    try:
        with mp.get_context("spawn").Pool(len(cpus)) as pool:
            runs = pool.starmap(_late_wakeups, [(cpu, int(a.seconds * 1000)) for cpu in cpus])
    finally:
        if fd is not None:
            os.close(fd)
    for cpu, (late, t0) in zip(cpus, runs):
        idx = np.flatnonzero(late > a.late_ms * 1e6)
        start, share = _band((t0 // H_NS + idx) % a.period_ms, a.period_ms, a.band_ms)
        p50, p99, mx = (np.percentile(late, (50, 99, 100)) / 1e3).round()
        print(f"cpu {cpu}: {len(idx)} of {len(late)} wake-ups later than {a.late_ms:g} ms "
              f"(lateness median / p99 / max {p50:.0f} / {p99:.0f} / {mx:.0f} µs); {share:.0%} of them at "
              f"{start}..{(start + a.band_ms - 1) % a.period_ms} ms modulo {a.period_ms} ms of CLOCK_MONOTONIC")


if __name__ == "__main__":
    main()
