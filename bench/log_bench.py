"""Benchmark of stoftsmc_daemon.log: hand-off cost, sustained 1 kHz logging per level (B/tick on disk,
writer CPU, writer RSS over the run), max rate, read speed, and the encoding comparison behind the choices.

    python bench/log_bench.py                 # 10 minutes at 1 kHz per level (the issue's figure)
    python bench/log_bench.py --minutes 1     # shorter
    python bench/log_bench.py --minutes 1 --levels compact --skip-extras

Synthetic signals: every measured joint field gets sensor-like noise (1e-4); references
are smooth (they are computed, not measured). A simulated run logs fewer B/tick
(its inputs are smoother); a real arm's encoders quantise q.

All times are medians unless marked; the machine is shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np
import zstandard

from stoftsmc_daemon.log import CycleLogger, codec, read_log
from stoftsmc_daemon.log.block import decode_block, encode_block
from stoftsmc_daemon.log.schema import CYCLE_FIELDS, N_JOINTS, RECORD_DTYPE

H = 1e-3  # s


def realistic_rows(n: int, seed: int = 0) -> np.ndarray:
    """Smooth signals plus sensor-like noise, as a simulated run would log (d_true finite)."""
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, RECORD_DTYPE)
    k = np.arange(n)
    rows["tick"], rows["t"] = k, k * H
    for i, f in enumerate(x for x in CYCLE_FIELDS if x.kind == "joint"):
        phase = k[:, None] * H * (0.5 + 0.1 * i) + np.arange(N_JOINTS)
        rows[f.name] = (i + 1) * np.sin(phase) + rng.normal(0, 1e-4, (n, N_JOINTS))
    rows["flags"] = (rng.random(n) < 0.01).astype(np.int64)
    rows["wake_late_ns"] = rng.integers(5_000, 80_000, n)
    rows["compute_ns"] = rng.integers(60_000, 200_000, n)
    return rows


def _json_payloads(rows: np.ndarray) -> list[bytes]:
    """The alternative: one JSON object per tick (finite values; NaN policy would add cost)."""
    cols = {f.name: rows[f.name].tolist() for f in CYCLE_FIELDS}
    enc = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    return [enc({name: cols[name][i] for name in cols}).encode() for i in range(len(rows))]


def _zstd_bytes_per_tick(payloads: list[bytes], per_chunk: int = 250) -> float:
    """Compressed size of the payloads in chunks of one flush period (0.25 s at 1 kHz)."""
    total = sum(len(zstandard.compress(b"".join(payloads[i:i + per_chunk])))
                for i in range(0, len(payloads), per_chunk))
    return total / len(payloads)


def compare_encodings(n: int = 5000) -> None:
    rows = realistic_rows(n)
    for name, enc, dec in (("cdr (full)", codec.encode_cycles, codec.decode_cycles),
                           ("json", _json_payloads, lambda ps: [json.loads(p) for p in ps]),
                           ("compact block", lambda r: [encode_block(r[i:i + 250]) for i in range(0, len(r), 250)],
                            lambda ps: [decode_block(p) for p in ps])):
        t0 = time.perf_counter()
        payloads = enc(rows)
        t1 = time.perf_counter()
        dec(payloads)
        t2 = time.perf_counter()
        per = len(payloads) / n  # payloads per tick (a block holds 250)
        print(f"  {name:13s} raw {np.mean([len(p) for p in payloads]) * per:6.0f} B/tick,"
              f" zstd {_zstd_bytes_per_tick(payloads, max(1, int(250 * per))) * per:5.0f}"
              f" B/tick, encode {(t1 - t0) / n * 1e6:6.2f} us/tick, decode {(t2 - t1) / n * 1e6:6.2f} us/tick")


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        parts = fh.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def _rss_kb(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS"))


def sustained(directory: str, minutes: float, level: str = "full", rotate_s: float | None = None) -> None:
    n = int(minutes * 60 / H)
    rows = realistic_rows(min(n, 60_000))
    smooth = np.arange(len(rows))[:, None] * H * 0.7 + np.arange(N_JOINTS)
    rows["q_ref"], rows["v_ref"], rows["a_ref"] = np.sin(smooth), 0.7 * np.cos(smooth), -0.49 * np.sin(smooth)
    cost = np.zeros(n, np.int64)
    base = np.zeros(n, np.int64)  # a 720-byte local numpy copy timed just before commit: the machine's floor
    late = np.zeros(n, np.int64)
    scratch = np.zeros(1, RECORD_DTYPE)
    with CycleLogger(directory, {"bench": "sustained"}, prefix=f"sustained-{level}", level=level,
                     rotate_s=rotate_s) as lg:
        pid = lg.writer_pid
        rec = lg.record
        cpu0, t_start = _proc_cpu_s(pid), time.monotonic()
        rss_early = None
        rss = []  # (minute, kB) every 10 s
        t0 = time.perf_counter_ns()
        pc = time.perf_counter_ns
        for k in range(n):
            deadline = t0 + int(k * H * 1e9)
            now = pc()
            if deadline > now:
                time.sleep((deadline - now) * 1e-9)
            late[k] = pc() - deadline
            rec[0] = rows[k % len(rows)]
            rec["tick"][0], rec["t"][0] = k, k * H
            a = pc()
            scratch[0] = rec[0]
            b = pc()
            lg.commit()
            c = pc()
            base[k], cost[k] = b - a, c - b
            if k == 10_000:
                rss_early = _rss_kb(pid)
            if k % 10_000 == 0 and k:
                rss.append((k * H / 60, _rss_kb(pid)))
        wall = time.monotonic() - t_start
        cpu = _proc_cpu_s(pid) - cpu0
        rss_end = _rss_kb(pid)
        dropped = lg.dropped
    files = lg.close()
    size = sum(os.path.getsize(f) for f in files)
    print(f"  {n} ticks in {wall:.1f} s; dropped {dropped}; loop wake late median {np.median(late) / 1e3:.0f} us,"
          f" p99 {np.percentile(late, 99) / 1e3:.0f} us")
    print(f"  hand-off commit(): median {np.median(cost) / 1e3:.2f} us, p99 {np.percentile(cost, 99) / 1e3:.2f} us,"
          f" max {cost.max() / 1e3:.0f} us (same-conditions baseline, a local 720-byte numpy copy:"
          f" median {np.median(base) / 1e3:.2f} us, p99 {np.percentile(base, 99) / 1e3:.2f} us)")
    slope = np.polyfit(*np.array(rss).T, 1)[0] if len(rss) >= 3 else float("nan")
    print(f"  [{level}] on disk {size / n:.0f} B/tick = {size / n * 1000 * 86400 / 1e9:.1f} GB/day at 1 kHz"
          f" ({size / 1e6:.1f} MB, {len(files)} file(s)); writer CPU {cpu / wall * 100:.1f} % of one core")
    print(f"  [{level}] writer RSS {rss_early} kB at 10 s -> {rss_end} kB at end ({slope:.0f} kB/min);"
          f" every 10 s: {' '.join(str(kb) for _, kb in rss)}")
    t = time.perf_counter()
    run = read_log(files)
    dt = time.perf_counter() - t
    print(f"  read_log: {run.n} ticks in {dt:.3f} s = {dt / run.n * 60_000:.3f} s per 60 s of 1 kHz log")


def hot_handoff(directory: str, n: int = 50_000) -> None:
    """commit() back to back (caches warm): the cost of the hand-off itself."""
    cost = np.zeros(n, np.int64)
    pc = time.perf_counter_ns
    with CycleLogger(directory, {"bench": "hot"}, prefix="hot", drop_when_full=False) as lg:
        for k in range(n):
            lg.record["tick"][0] = k
            a = pc()
            lg.commit()
            cost[k] = pc() - a
    print(f"  commit() back to back: median {np.median(cost) / 1e3:.2f} us, p99 {np.percentile(cost, 99) / 1e3:.2f} us")


def max_rate(directory: str, seconds: float) -> None:
    """Commit as fast as possible with drop_when_full=False: the writer's sustainable rate."""
    rows = realistic_rows(10_000)
    with CycleLogger(directory, {"bench": "max"}, prefix="max", drop_when_full=False) as lg:
        rec = lg.record
        t0 = time.perf_counter()
        k = 0
        while time.perf_counter() - t0 < seconds:
            rec[0] = rows[k % len(rows)]
            rec["tick"][0], rec["t"][0] = k, k * H
            lg.commit()
            k += 1
        lg.close()
        dt = time.perf_counter() - t0
    print(f"  {k} records written in {dt:.1f} s (incl. close): {k / dt:.0f} records/s sustained")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0, help="length of the 1 kHz sustained run")
    p.add_argument("--max-rate-s", type=float, default=5.0, help="length of the as-fast-as-possible run")
    p.add_argument("--dir", default=None, help="where to write logs (default: a temporary directory)")
    p.add_argument("--levels", default="full,compact", help="comma-separated log levels for the sustained run")
    p.add_argument("--rotate-s", type=float, default=None, help="rotate every S s of the sustained run")
    p.add_argument("--skip-extras", action="store_true", help="only the sustained run(s)")
    args = p.parse_args(argv)
    directory = args.dir or tempfile.mkdtemp(prefix="stoftsmc-logbench-")
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, logs in {directory}")
    if not args.skip_extras:
        print("encoding comparison (5000 realistic ticks, zstd chunks of 250):")
        compare_encodings()
        print("hand-off, warm:")
        hot_handoff(directory)
        print("max rate:")
        max_rate(directory, args.max_rate_s)
    for level in args.levels.split(","):
        print(f"sustained 1 kHz for {args.minutes:g} min (absolute deadlines), level {level}:")
        sustained(directory, args.minutes, level, args.rotate_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
