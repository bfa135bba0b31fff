"""Soak: ``stoftsmc run`` against ``stoftsmc simdrive`` for a long time (1 h by hand), figures per window.

demo.yaml at h = 1 ms on private localcan channels, no reference named (the daemon holds the
measured pose: motion only when asked), law PD + gravity (as bench/loop_bench.py: the
equivalent-control law goes unstable when a loaded host makes feedback stale for long) and
fault thresholds relaxed so the run lasts. Every ``--sample`` s it reads the resident set
(VmRSS) of the daemon and of its log writer, the daemon's pages locked in memory (smaps_rollup
``Locked``: proportional, a page shared with another process counts a share) and its mappings marked
locked (VmLck: with ``MLOCK_ONFAULT`` a page of those is locked only once touched); after the run it
reads the log window by
window (``--window`` s, default 5 min) and prints per window:

- RSS of the daemon and the writer, and the daemon's locked memory, at the window's end (MB),
- ticks executed, ticks on time (fresh feedback, no overrun), ticks skipped after overruns,
- feedback-to-setpoint latency and wake-up lateness, p50 / p99 / p99.9 / max (µs),
- records dropped by the log (ticks missing from the log that the loop did execute).

Asserts nothing; CI does not run it. Say "measured under load" for figures taken on a shared host.

    python bench/soak.py --seconds 3600 [--window 300] [--label "under load"]
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from stoftsmc_daemon.config import load_config_data
from stoftsmc_daemon.log.writer_main import writer_of

REPO = Path(__file__).resolve().parent.parent
PCTS = (50, 99, 99.9, 100)


def _config(tmp: Path) -> Path:
    d = load_config_data(REPO / "config" / "demo.yaml")
    d["h"] = 0.001
    d["bus"]["channels"]["can0"]["channel"] = f"soak{os.getpid()}-0"
    d["bus"]["channels"]["can1"]["channel"] = f"soak{os.getpid()}-1"
    d["safety"]["feedback_missing_ticks"] = 1_000_000
    d["safety"]["overrun_ticks"] = 1_000_000
    d["bus"]["heartbeat_consumer_ms"] = 2000        # a long host stall is a figure here, not the end
    # nor a drive-side SYNC loss (0x1007): this VM stalled 203 ms once; 238 periods is the most the
    # SYNC counter (0x1019 = 240) can tell apart
    d["bus"]["cia402"]["sync_window_ms"] = 230
    d["controller"]["law"] = "pd-gravity"
    # a soak measures what the host does, also when its exchange is past the deadline at start-up
    d["safety"]["start_exchange_check"] = False
    out = tmp / "soak.yaml"
    out.write_text(yaml.safe_dump(d))
    return out


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "stoftsmc_daemon.cli", *map(str, args)]


def _status_mb(pid: int | None, key: str = "VmRSS", file: str = "status") -> float:
    """A size line of /proc/PID/status (VmRSS: resident; VmLck: mappings marked locked, touched or
    not) or of smaps_rollup (Locked: pages locked in memory), MB."""
    if pid is None:
        return float("nan")
    try:
        with open(f"/proc/{pid}/{file}") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")




def _faults(pid: int) -> tuple[int, int]:
    """(minor, major) page faults of ``pid`` so far (/proc/PID/stat fields 10 and 12)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            f = fh.read().rsplit(")", 1)[1].split()
        return int(f[7]), int(f[9])
    except (OSError, IndexError, ValueError):
        return -1, -1


def _pcts(x) -> str:
    if not len(x):
        return "-"
    v = np.percentile(np.asarray(x, dtype=np.float64) / 1000.0, PCTS)
    return " / ".join(f"{a:.0f}" for a in v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0, help="length of the run (default %(default)s)")
    ap.add_argument("--window", type=float, default=300.0, help="report window, s (default %(default)s)")
    ap.add_argument("--sample", type=float, default=10.0, help="RSS sampling period, s (default %(default)s)")
    ap.add_argument("--label", default="", help='printed with the figures (e.g. "under load")')
    args = ap.parse_args()

    from stoftsmc_base.errors import LogFormatError
    from stoftsmc_daemon.log import read_log
    from stoftsmc_daemon.log.schema import FLAG_OVERRUN, FLAG_STALE_FEEDBACK

    with tempfile.TemporaryDirectory(prefix="stoftsmc-soak-") as tmpdir:
        tmp = Path(tmpdir)
        config = _config(tmp)
        notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        name = f"stoftsmc-soak-{os.getpid()}"
        notify.bind("\0" + name)
        sim = subprocess.Popen(_cli("simdrive", "--config", config), cwd=REPO, stdout=subprocess.PIPE, text=True)
        if not sim.stdout.readline().startswith("simdrive: ready"):
            print("soak: simdrive did not start", file=sys.stderr)
            return 1
        env = dict(os.environ, NOTIFY_SOCKET="@" + name)
        daemon = subprocess.Popen(_cli("run", "--config", config, "--log-dir", tmp / "logs", "--duration",
                                       args.seconds, "--rt-priority", "0"), cwd=REPO, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        notify.settimeout(1.0)
        t_ready = time.monotonic() + 300
        while True:
            try:
                if b"READY=1" in notify.recv(4096):
                    break
            except TimeoutError:
                pass
            if daemon.poll() is not None or time.monotonic() > t_ready:
                daemon.kill()
                sim.terminate()
                print(f"soak: the daemon did not get ready: {daemon.communicate()[1].strip()[-500:]}", file=sys.stderr)
                return 1
        t0 = time.monotonic()
        faults0 = faults = _faults(daemon.pid)
        writer = writer_of(daemon.pid)
        samples: list[tuple[float, ...]] = []   # (s since ready, daemon, writer, locked, VmLck: MB)
        while daemon.poll() is None:
            faults = _faults(daemon.pid) if daemon.poll() is None else faults
            samples.append((time.monotonic() - t0, _status_mb(daemon.pid), _status_mb(writer),
                            _status_mb(daemon.pid, "Locked", "smaps_rollup"), _status_mb(daemon.pid, "VmLck")))
            time.sleep(min(args.sample, max(0.1, args.seconds + 5 - (time.monotonic() - t0))))
        out, err = daemon.communicate()
        sim.terminate()
        sim.wait(timeout=30)
        files = sorted(str(p) for p in (tmp / "logs").glob("*.mcap"))
        print(f"soak{' (' + args.label + ')' if args.label else ''}: {args.seconds:g} s at h = 1 ms, "
              f"exit {daemon.returncode}; {out.splitlines()[0] if out else ''}")
        if daemon.returncode != 0:
            print(err.strip().splitlines()[-1] if err.strip() else "", file=sys.stderr)
        print(f"daemon page faults from READY to the last sample: {faults[0] - faults0[0]} minor, "
              f"{faults[1] - faults0[1]} major")
        print("| window (min) | daemon RSS MB | daemon locked MB | daemon VmLck MB | writer RSS MB | ticks | on time | "
              "skipped | latency p50/p99/p99.9/max us | wake-up late p50/p99/p99.9/max us | dropped |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---|---|---:|")
        try:
            c = read_log(files, allow_truncated=True).cycles     # once: each read decodes every file
        except LogFormatError as exc:
            print(f"no log to read: {exc}", file=sys.stderr)
            return 1
        n_win = int(np.ceil(args.seconds / args.window))
        for w in range(n_win):
            lo, hi = w * args.window, min((w + 1) * args.window, args.seconds)
            sel = (c["t"] >= lo) & (c["t"] < hi)
            if not sel.any():                   # a run that ended early: no ticks from here on
                print(f"| {lo / 60:.0f}-{hi / 60:.0f} | no ticks (the run ended at t = {float(c['t'][-1]):.1f} s) |")
                break
            ticks, flags = c["tick"][sel], c["flags"][sel]
            skipped = int((np.diff(ticks) - 1)[(flags[1:] & FLAG_OVERRUN) != 0].sum()) if len(ticks) > 1 else 0
            gaps = int((np.diff(ticks) - 1)[(flags[1:] & FLAG_OVERRUN) == 0].sum()) if len(ticks) > 1 else 0
            on_time = int(((flags & (FLAG_OVERRUN | FLAG_STALE_FEEDBACK)) == 0).sum())
            rss = [s for s in samples if s[0] <= hi]
            d_mb, w_mb, l_mb, vl_mb = rss[-1][1:] if rss else (float("nan"),) * 4
            print(f"| {lo / 60:.0f}-{hi / 60:.0f} | {d_mb:.1f} | {l_mb:.1f} | {vl_mb:.1f} | {w_mb:.1f} | "
                  f"{int(sel.sum())} | {on_time} | {skipped} | {_pcts(c['latency_ns'][sel])} | "
                  f"{_pcts(c['wake_late_ns'][sel])} | {gaps} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
