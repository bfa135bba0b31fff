"""Benchmark: N consecutive ``stoftsmc demo --duration S`` runs; ticks on time, faults, start-up refusals.

Each run is the shipped demo (h = 1 ms, built-in bus, simulated drive; demo.yaml, only its two
localcan channels renamed to this script's own, so that another demo on the host does not share
the drives) in its own log folder;
its report is parsed: the daemon's final state (``state: ...``), the tick line (``ticks on time
X of Y (P %)``, bench figures from the log), and the exit. A run is

- ``ok``: exit 0, state STOPPED;
- ``refused``: exit 1 before any tick was logged, "motion not started" (a clean refusal at start-up,
  e.g. the exchange measured during the brakes-release rounds above the feedback deadline; the
  daemon's state then reads FAULT), its line printed;
- ``FAULT``: any other run ending in the daemon's state FAULT, its reason printed;
- ``error``: anything else (the demo did not start, ...), its last line printed.

Options: ``--no-start-check`` turns the start-up exchange check off (the loop on a host the check
would refuse); ``--busy`` keeps one core busy beside the runs (``stress-ng --cpu 1``; the script says so
and stops if stress-ng is not installed: ``apt-get install stress-ng``); ``--lossy`` runs the demo
on a config whose simulated drive loses every drive's TPDOs for 4 consecutive SYNCs of every 250
(``sim.lossy.burst``, stoftsmc_drivers/sim/lossy.py), Case I, and prints each run's MAE / MAXE per joint (deg,
over the logged ticks before the stop ramp). Prints a table, the median ticks-on-time and the
fault count. Without ``--keep`` the runs' folders are removed, but for those that faulted or failed:
their logs and the demo's output (``demo.out``) stay, and the script names the folder. Asserts
nothing; on a shared machine say so when quoting it.

    python bench/demo_repeat.py [-n 30] [--duration 10] [--busy] [--lossy] [--no-start-check] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

LOSSY = {"burst": {"length": 4, "every": 250}}     # issue 22's lossy bus: 1.6 % of feedback, in bursts
_ON_TIME = re.compile(r"ticks on time (\d+) of (\d+) \(([\d.]+) %\)")
_STATE = re.compile(r"^state: (\w+)(?: \((.*)\))?$", re.M)


def _config(folder: Path, lossy: bool, start_check: bool = True) -> Path:
    """demo.yaml on channels of this script's own (the built-in bus is one per host: another demo
    on can0/can1 at the same time would share the drives), plus the lossy bus if asked."""
    own = {name: {"channel": f"demo-repeat-{os.getpid()}-{name}"} for name in ("can0", "can1")}
    over: dict = {"base": "demo.yaml", "bus": {"channels": own}}
    if lossy:
        over["sim"] = {"lossy": LOSSY}
    if not start_check:
        over["safety"] = {"start_exchange_check": False}
    path = folder / ("demo-repeat-lossy.yaml" if lossy else "demo-repeat.yaml")
    path.write_text(yaml.safe_dump(over))
    return path


def _errors(log_lines: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """(MAE, MAXE) per joint, deg, of a run's log over the ticks before its stop ramp; None without a log."""
    from stoftsmc_daemon.log import read_log
    from stoftsmc_daemon.log.schema import FLAG_STOP_RAMP

    if not log_lines:
        return None
    run = read_log(log_lines)
    c = run.cycles
    sel = (c["flags"] & FLAG_STOP_RAMP) == 0
    if not sel.any():
        return None
    e = np.degrees(np.abs(c["e1"][sel]))
    return e.mean(axis=0), e.max(axis=0)


def one_run(i: int, args: argparse.Namespace, folder: Path, config: Path) -> dict:
    log_dir = folder / f"run{i:02d}"
    cmd = [sys.executable, "-m", "stoftsmc_daemon.cli", "demo", "--duration", f"{args.duration:g}",
           "--log-dir", str(log_dir), "--case", "I", "--config", str(config)]
    t0 = time.monotonic()
    p = subprocess.run(cmd, capture_output=True, text=True)
    out, err = p.stdout, p.stderr
    log_dir.mkdir(parents=True, exist_ok=True)
    (log_dir / "demo.out").write_text(f"$ {' '.join(cmd)}\nexit {p.returncode}\n--- stdout\n{out}--- stderr\n{err}")
    last = (err.strip().splitlines() or out.strip().splitlines() or [""])[-1]
    m = _ON_TIME.search(out)
    states = _STATE.findall(out)
    logs = [ln[5:].strip() for ln in out.splitlines() if ln.startswith("log: ")]
    row = {"run": i + 1, "exit": p.returncode, "wall_s": time.monotonic() - t0,
           "on_time_pct": float(m.group(3)) if m else None, "ticks": int(m.group(2)) if m else 0,
           "state": states[-1][0] if states else None, "why": "", "errors": None}
    if p.returncode == 1 and row["ticks"] == 0 and "motion not started" in out + err:
        # the daemon's state says FAULT: no motion, arm braked; the line with the measured figures
        row["kind"], row["why"] = "refused", next(ln for ln in (out + err).splitlines() if "motion not started" in ln)
    elif row["state"] == "FAULT":
        row["kind"], row["why"] = "FAULT", states[-1][1] or last
    elif p.returncode == 0 and row["state"] == "STOPPED":
        row["kind"] = "ok"
    else:
        row["kind"], row["why"] = "error", last
    if args.lossy:
        try:
            row["errors"] = _errors(logs)
        except Exception as exc:          # a log the daemon could not finish: say so, go on
            row["why"] = (row["why"] + f"; log unreadable: {exc}").lstrip("; ")
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", "--runs", type=int, default=30, help="consecutive demos (default %(default)s)")
    ap.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds each (default %(default)s)")
    ap.add_argument("--busy", action="store_true", help="keep one core busy beside them (stress-ng --cpu 1)")
    ap.add_argument("--lossy", action="store_true",
                    help="bursts of 4 lost SYNC answers every 250 SYNCs on every drive; print MAE/MAXE per joint")
    ap.add_argument("--no-start-check", action="store_true",
                    help="safety.start_exchange_check off: what the loop does on a host the check would refuse")
    ap.add_argument("--keep", metavar="DIR",
                    help="keep every run's log and output in DIR (default: a temporary folder, removed "
                         "but for the runs that faulted or failed)")
    args = ap.parse_args()
    if args.runs < 1 or args.duration <= 0:
        ap.error("--runs must be >= 1 and --duration > 0")
    stress = None
    if args.busy:
        exe = shutil.which("stress-ng")
        if exe is None:
            print("demo_repeat: --busy needs stress-ng, which is not installed (apt-get install stress-ng); "
                  "nothing run", file=sys.stderr)
            return 2
        stress = subprocess.Popen([exe, "--cpu", "1", "--quiet"], stdout=subprocess.DEVNULL,
                                  stderr=subprocess.DEVNULL)
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="demo-repeat-"))
    folder.mkdir(parents=True, exist_ok=True)
    config = _config(folder, args.lossy, start_check=not args.no_start_check)
    print(f"demo_repeat: {args.runs} x stoftsmc demo --duration {args.duration:g} --case I"
          + (" (lossy bus: bursts of 4 every 250 SYNCs, every drive)" if args.lossy else "")
          + (", one core kept busy (stress-ng --cpu 1)" if stress else "")
          + (", start-up exchange check off" if args.no_start_check else ""), flush=True)
    rows = []
    try:
        for i in range(args.runs):
            r = one_run(i, args, folder, config)
            rows.append(r)
            pct = "-" if r["on_time_pct"] is None else f"{r['on_time_pct']:.2f}"
            line = f"{r['run']:>3}  {r['kind']:<8} exit {r['exit']}  on time {pct:>6} %  ticks {r['ticks']:>6}"
            if r["errors"] is not None:
                mae, maxe = r["errors"]
                line += (f"  MAE {' '.join(f'{x:.4f}' for x in mae)}  MAXE {' '.join(f'{x:.3f}' for x in maxe)} deg")
            print(line + (f"  | {r['why']}" if r["why"] else ""), flush=True)
    finally:
        if stress is not None:
            stress.terminate()
            stress.wait()
        if not args.keep:     # a fault's log and output stay, so its mechanism can be read
            bad = [r["run"] for r in rows if r["kind"] in ("FAULT", "error")]
            for r in rows:
                if r["run"] not in bad:
                    shutil.rmtree(folder / f"run{r['run'] - 1:02d}", ignore_errors=True)
            if bad:
                print(f"kept the logs and output of runs {', '.join(map(str, bad))} in {folder}")
            else:
                shutil.rmtree(folder, ignore_errors=True)
    on_time = [r["on_time_pct"] for r in rows if r["on_time_pct"] is not None]
    kinds = [r["kind"] for r in rows]
    print(f"median ticks on time: {np.median(on_time):.2f} % over {len(on_time)} runs" if on_time
          else "median ticks on time: no run reported it")
    print(f"faults: {kinds.count('FAULT')} of {len(rows)}; clean refusals at start-up: {kinds.count('refused')}; "
          f"other errors: {kinds.count('error')}")
    errs = [r["errors"] for r in rows if r["errors"] is not None]
    if errs:
        mae = np.max([e[0] for e in errs], axis=0)
        maxe = np.max([e[1] for e in errs], axis=0)
        print(f"worst over runs, per joint (deg): MAE {' '.join(f'{x:.4f}' for x in mae)}; "
              f"MAXE {' '.join(f'{x:.3f}' for x in maxe)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
