"""Loop timing at 1 kHz on this host, localcan and udp_multicast in one run, each beside cyclictest.

For each bus (``--buses``, default ``localcan,udp_multicast``) runs ``stoftsmc simdrive`` +
``stoftsmc run`` (demo.yaml at h = 1 ms on private channels, Case II: hold then payload, so
the arm stays put whatever the timing does; the configured law, STO-FTSMC, or ``--law``; fault
thresholds relaxed so the run lasts) for ``--seconds`` s and, at the same time, ``cyclictest`` at the same interval
and priority (SCHED_FIFO 50, locked memory). Per bus it prints median / p99 / p99.9 / max of
- the exchange: wake-up to this tick's feedback received (SYNC out, 6 TPDOs back),
  i.e. ``compute_ns - latency_ns`` of the log,
- the daemon's own work: feedback received to setpoints sent (``latency_ns``),
- wake-up lateness (``wake_late_ns``) and cyclictest's at the same percentiles,
and the ticks on time (:mod:`stoftsmc_daemon.tick_report`: executed with fresh feedback and
not after an overrun, over every tick of the span). The headline figure is a ratio: the share
of ticks the daemon lost against the share a two-thread cyclictest, run at the same time, would
have lost by its own late wake-ups (each wake-up later than 0.6 ms costs ceil(latency / 1 ms)
ticks). Then, unless ``--no-floor``, the same for ``bench/lockstep_floor.py``'s pair: two processes
with the daemon's tick rules on localcan and no work in them, beside its own cyclictest: what a
design of two processes in lockstep loses on this host before any law, plant or log runs. Asserts nothing.

    python bench/loop_bench.py [--seconds 60] [--buses localcan,udp_multicast] [--law pd-gravity] [--pin] [--no-floor]

Needs ``cyclictest`` (Debian ``rt-tests``: ``apt-get install -y --no-install-recommends rt-tests``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from stoftsmc_daemon.config import load_config_data

REPO = Path(__file__).resolve().parent.parent
PCTS = (50, 99, 99.9, 100)


def _config(tmp: Path, interface: str, law: str | None) -> Path:
    d = load_config_data(REPO / "config" / "demo.yaml")
    d["h"] = 0.001  # the benchmark is the 1 kHz loop, whatever rate the demo runs at
    k = 100 + os.getpid() % 100
    channels = {"udp_multicast": (f"239.76.{k}.2", f"239.76.{k}.3"),
                "localcan": (f"bench{os.getpid()}-0", f"bench{os.getpid()}-1")}[interface]
    d["bus"]["interface"] = interface
    d["bus"]["channels"]["can0"]["channel"], d["bus"]["channels"]["can1"]["channel"] = channels
    # A benchmark measures timing; it must not end at the first late feedback.
    d["safety"]["feedback_missing_ticks"] = 1_000_000
    d["safety"]["overrun_ticks"] = 1_000_000
    d["bus"]["cia402"]["sync_window_ms"] = 200      # nor at a drive-side SYNC loss (0x1007)
    # The shipped law by default: its own work is the figure that matters. --law pd-gravity if the
    # host makes so many ticks stale that STO-FTSMC ends at an overspeed fault (one tick late with the
    # realistic plant's delay is two, where its loop radius is 1.12: check-config [6]).
    if law:
        d["controller"]["law"] = law
    out = tmp / f"bench-{interface}.yaml"
    out.write_text(yaml.safe_dump(d))
    return out


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "stoftsmc_daemon.cli", *map(str, args)]


def _cyclictest(seconds: float, interval_us: int):
    exe = shutil.which("cyclictest")
    if exe is None:
        return None, "cyclictest not installed (apt-get install -y --no-install-recommends rt-tests)"
    # two threads, as the loop has two real-time processes at 1 kHz (the daemon, the simulated drive)
    cmd = [exe, "-m", "-p", "50", "-t", "2", "-i", str(interval_us), "-D", f"{int(seconds)}s", "-q", "-h", "20000"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), " ".join(cmd)


def _ticks_lost(counts: dict[int, int], late_us: float = 600.0, period_us: float = 1000.0) -> float | None:
    """The share of ticks cyclictest's own stalls would cost a 1 kHz loop: every wake-up later than
    ``late_us`` costs ceil(latency / period) ticks (the feedback budget is gone; longer ones skip ticks).
    ``counts``: cyclictest's histogram, µs -> samples."""
    total = sum(counts.values())
    lost = sum(n * -(-us // int(period_us)) for us, n in counts.items() if us > late_us)
    return lost / total if total else None


def _histograms(text: str) -> list[dict[int, int]]:
    """cyclictest -h output: lines 'US COUNT_THREAD0 COUNT_THREAD1 ...' -> one {us: count} per thread."""
    per: list[dict[int, int]] = []
    for line in text.splitlines():
        if line.startswith("#") or not line.strip():
            continue
        parts = line.split()
        if len(parts) >= 2 and parts[0].isdigit():
            while len(per) < len(parts) - 1:
                per.append({})
            for t, n in enumerate(parts[1:]):
                per[t][int(parts[0])] = int(n)
    return per


def _histogram(text: str) -> dict[int, int]:
    """All threads' samples together: {us: count}."""
    counts: dict[int, int] = {}
    for h in _histograms(text):
        for us, n in h.items():
            counts[us] = counts.get(us, 0) + n
    return counts


def _hist_percentiles(text: str) -> tuple[np.ndarray, int] | None:
    """cyclictest -h output: lines 'US COUNT'; returns (percentiles in us, overflows)."""
    counts = _histogram(text)
    overflow = 0
    for line in text.splitlines():
        if line.startswith("# Histogram Overflows"):
            overflow = int(line.split(":")[1].split()[0])
    if not counts:
        return None
    us = np.array(sorted(counts))
    n = np.array([counts[u] for u in us])
    cdf = np.cumsum(n) / n.sum()
    pct = np.array([us[np.searchsorted(cdf, p / 100.0)] if p < 100 else us[n > 0].max() for p in PCTS])
    mx = [max(int(v) for v in line.split(":")[1].split()) for line in text.splitlines()
          if line.startswith("# Max Latencies")]
    if mx:
        pct[-1] = max(pct[-1], mx[0])
    return pct.astype(float), overflow


def _row(name: str, x_us) -> str:
    p = np.percentile(np.asarray(x_us, dtype=float), PCTS)
    return f"| {name} | " + " | ".join(f"{v:.0f}" for v in p) + " |"


def _run(interface: str, seconds: float, tmp: Path, law: str | None, pin: bool) -> int:
    from stoftsmc_daemon.log import read_log
    from stoftsmc_daemon.tick_report import tick_report

    config = _config(tmp, interface, law)
    # --pin: the daemon alone on the last CPU, the simulated drives on the others (isolcpus on a real PC)
    last = max(os.sched_getaffinity(0))
    others = set(os.sched_getaffinity(0)) - {last}
    sim = subprocess.Popen(_cli("simdrive", "--config", config, "--case", "II", "--once"), cwd=REPO,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=(lambda: os.sched_setaffinity(0, others)) if pin and others else None)
    ct, ct_cmd = None, ""
    try:
        line = sim.stdout.readline()
        if not line.startswith("simdrive: ready"):
            print(f"{interface}: simdrive did not start: {line!r} {sim.stderr.read()}", file=sys.stderr)
            return 1
        cpu = ("--cpu", last) if pin and others else ()
        daemon = subprocess.Popen(_cli("run", "--config", config, "--case", "II", "--duration", seconds,
                                       "--log-dir", tmp / f"logs-{interface}", *cpu), cwd=REPO, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)  # cyclictest during the loop, not during the daemon's start-up
        ct, ct_cmd = _cyclictest(seconds - 4.0, 1000)
        out, err = daemon.communicate()
        ct_out = ""
        if ct is not None:
            ct_out, _ = ct.communicate()
    finally:
        for p in (sim, ct):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(10)
    files = [ln[5:].strip() for ln in out.splitlines() if ln.startswith("log: ")]
    if not files:
        print(f"{interface}: daemon produced no log:\n{out}\n{err}", file=sys.stderr)
        return 1
    c = read_log(files).cycles
    stop = [ln for ln in out.splitlines() if ln.startswith(("state:", "ticks:"))]
    late, comp, lat = c["wake_late_ns"] / 1e3, c["compute_ns"] / 1e3, c["latency_ns"] / 1e3
    print(f"### {interface}: {seconds:g} s at h = 1 ms (simdrive at SCHED_FIFO 40), {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f}")
    print("\n".join(stop))
    print(tick_report(c).line())
    print()
    print("| us | median | p99 | p99.9 | max |")
    print("|---|---:|---:|---:|---:|")
    print(_row("exchange (wake-up to feedback received)", comp - lat))
    print(_row("daemon's own work (feedback to setpoints sent, latency_ns)", lat))
    print(_row("daemon wake-up lateness", late))
    res = _hist_percentiles(ct_out) if ct_out else None
    if res is None:
        print(f"| cyclictest | n/a ({ct_cmd or 'no output'}) | | | |")
    else:
        pct, overflow = res
        print("| cyclictest wake-up latency | " + " | ".join(f"{v:.0f}" for v in pct) + " |")
        ours = np.percentile(late, PCTS)
        print("| ratio daemon / cyclictest | " + " | ".join(
            f"{o / max(v, 1.0):.2f}" for o, v in zip(ours, pct)) + " |")
        print(f"\ncyclictest: {ct_cmd} ({overflow} samples over 20 ms)")
        rep = tick_report(c)
        ours_lost = 1.0 - rep.on_time / rep.span if rep.span else float("nan")
        _print_ratio("daemon", ours_lost, rep.span, ct_out)
    print(f"log: {files[0]}\n")
    return 0


def _print_ratio(who: str, lost: float, span: int, ct_out: str) -> float | None:
    """Print ``who``'s share of ticks lost against cyclictest's floor in the same window; returns the ratio."""
    per = [x for x in (_ticks_lost(h) for h in _histograms(ct_out)) if x is not None]
    if not per:
        return None
    floor = float(np.mean(per))
    print(f"cyclictest's own wake-ups later than 0.6 ms would cost {floor * 100:.2f} % of 1 ms ticks "
          f"(mean of its {len(per)} threads: " + ", ".join(f"{x * 100:.2f} %" for x in per)
          + "; the host's floor for a real-time process beside another)")
    ratio = lost / floor if floor > 0 else float("inf")
    print(f"ticks lost: {who} {lost * 100:.2f} % of {span} ticks against cyclictest's "
          f"{floor * 100:.2f} % in the same run: ratio {ratio:.2f} (goal <= 1.5)")
    return ratio


def _run_floor(seconds: float) -> int:
    """bench/lockstep_floor.py's pair (the daemon's tick rules, no work) beside a cyclictest, as a bus is run."""
    from lockstep_floor import floor_run

    print(f"### lockstep floor: {seconds:g} s at h = 1 ms, two processes on localcan with no work "
          f"(bench/lockstep_floor.py), {os.cpu_count()} CPUs")
    ct, ct_cmd = _cyclictest(seconds - 4.0, 1000)
    try:
        time.sleep(0.0 if ct is None else 1.0)
        run = floor_run(seconds - 2.0)
        ct_out = ct.communicate()[0] if ct is not None else ""
    finally:
        if ct is not None and ct.poll() is None:
            ct.terminate()
            ct.wait(10)
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(run.line())
    print()
    print("| us | median | p99 | p99.9 | max |")
    print("|---|---:|---:|---:|---:|")
    print(_row("exchange (wake-up to the sixth answer)", run.exchange_us))
    print(_row("wake-up lateness", run.late_us))
    if ct_out:
        print(f"\ncyclictest: {ct_cmd}")
        _print_ratio("lockstep floor", run.lost_share, run.span, ct_out)
    else:
        print(f"\ncyclictest: n/a ({ct_cmd or 'no output'})")
    print()
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each bus's run (default 60)")
    ap.add_argument("--buses", default="localcan,udp_multicast",
                    help="comma-separated interfaces, run one after the other (default localcan,udp_multicast)")
    ap.add_argument("--law", default=None, help="control law (default: the config's, sto-ftsmc)")
    ap.add_argument("--pin", action="store_true",
                    help="daemon on the last CPU (run --cpu), simdrive on the others; its log writer is not pinned")
    ap.add_argument("--no-floor", action="store_true",
                    help="skip the lockstep floor run (bench/lockstep_floor.py beside its own cyclictest)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="loop-bench-"))
    rc = 0
    for interface in args.buses.split(","):
        rc |= _run(interface.strip(), args.seconds, tmp, args.law, args.pin)
    if not args.no_floor:
        rc |= _run_floor(args.seconds)
    return rc


if __name__ == "__main__":
    sys.exit(main())
