"""Benchmark: replay speed against real time.

Writes a Case I log with `stoftsmc sim --out` (default 60 s), then times
`stoftsmc replay --check` on it: the whole process, and inside one process the
read and the re-run separately (medians of --repeat runs). Target ≥ 50× real
time. Prints its figures; asserts nothing.

    python bench/replay_bench.py [--seconds 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cli = [sys.executable, "-m", "stoftsmc_daemon.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "case1.mcap"
        subprocess.run(cli + ["sim", "--config", str(ROOT / "config/ur5.yaml"), "--case", "I",
                              "--duration", str(args.seconds), "--out", str(log)], check=True, stdout=subprocess.DEVNULL)
        whole = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            subprocess.run(cli + ["replay", str(log), "--check"], check=True, stdout=subprocess.DEVNULL)
            whole.append(time.perf_counter() - t0)
        from stoftsmc_daemon.log import read_log
        from stoftsmc_daemon.replay_check import check

        reads, reruns = [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run = read_log([str(log)])
            t1 = time.perf_counter()
            check(run, run.config)
            reads.append(t1 - t0)
            reruns.append(time.perf_counter() - t1)
        size = log.stat().st_size
    s = args.seconds
    w, r, c = statistics.median(whole), statistics.median(reads), statistics.median(reruns)
    print(f"\nreplay of a {s:g} s Case I log ({size / 1e6:.1f} MB), medians of {args.repeat}:")
    print("| what | wall s | x real time |")
    print("|---|---:|---:|")
    print(f"| whole `stoftsmc replay --check` process | {w:.2f} | {s / w:.1f} |")
    print(f"| read_log | {r:.2f} | {s / r:.1f} |")
    print(f"| re-run + bitwise compare | {c:.2f} | {s / c:.1f} |")
    print(f"| read + re-run (in process) | {r + c:.2f} | {s / (r + c):.1f} |")


if __name__ == "__main__":
    main()
