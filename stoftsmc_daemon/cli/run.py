"""``stoftsmc run``: the daemon. Controls the arm over CAN at 1/h until the duration, a signal or a fault.

Motion only when asked: without ``--case`` or ``--trajectory`` it holds the pose it
measures at start-up. Faults latch: a drive in Fault at start-up stops the start
(exit 1, naming the joint and its fault) unless ``--reset-faults`` is given.

Exit 0 after a controlled stop (duration reached, SIGTERM, SIGINT/Ctrl-C): current
ramped to zero over ``safety.stop_ramp_s``, drives disabled, log complete.
Exit 1 after a fault, with one line naming the cause (current was zeroed in the
tick the fault was seen); with a command port (``--control``) the daemon stays up in
FAULT until ``reset_faults`` (docs/command-port.md). Exit 2 for bad input (config, options).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from stoftsmc_base.errors import InputError, RuntimeFault

from ..config import CASES, load_config
from ..loop import RT_PRIORITY

REPORT_S = 60.0    # s of controller time the report's figures cover at most: read in 0.3 s here (log.tail)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, help="YAML config with a bus section")
    p.add_argument("--duration", type=float, metavar="S",
                   help="controlled stop after S seconds (default: run until SIGTERM/SIGINT)")
    p.add_argument("--log-dir", default="logs", metavar="D",
                   help="folder for the MCAP cycle log, created if missing (default %(default)s)")
    ref = p.add_mutually_exclusive_group()
    ref.add_argument("--case", choices=CASES, default=None,
                     help="track the reference of this case of the config (default: hold the measured pose)")
    ref.add_argument("--trajectory", metavar="FILE", default=None,
                     help="track the waypoints in FILE: .csv rows t,q1..q6 (s, rad) or .yaml "
                          "{segment_time: S, waypoints: [[q1..q6], ...]}, quintic rest-to-rest from the measured "
                          "pose (default: hold the measured pose)")
    p.add_argument("--control", metavar="PATH", default=None,
                   help="serve the command port (JSON-RPC 2.0, docs/command-port.md) on a Unix socket at PATH "
                        "(default: control.socket of the config, or the socket systemd passes; none: no port)")
    p.add_argument("--reset-faults", action="store_true",
                   help="clear drive faults at start-up (fault reset); without it a faulted drive stops the start")
    p.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="P",
                   help="the loop's SCHED_FIFO priority, 0 = normal scheduling (default %(default)s); the helper "
                        "threads run below it, at realtime.helper_priority of the config")
    p.add_argument("--cpu", type=int, action="append", metavar="N",
                   help="pin the loop to CPU N (repeatable; the helper threads (command port, live view, heartbeat) "
                        "then keep off it; default: no pinning)")
    p.add_argument("--feedback-deadline", type=float, default=0.6, metavar="F",
                   help="wait for feedback until F*h after wake-up, then use the last values (default %(default)s)")
    p.add_argument("--no-mlock", action="store_true", help="do not lock memory (page faults may stall ticks)")
    p.add_argument("--cpu-latency-us", type=int, default=0, metavar="US",
                   help="while running, ask the kernel (PM QoS, /dev/cpu_dma_latency) to keep idle CPUs able to "
                        "wake within US µs: 0 keeps them out of deep idle states, as cyclictest does; "
                        "-1 = no request (default %(default)s)")


def run(args: argparse.Namespace) -> int:
    from ..daemon import Daemon

    cfg = load_config(args.config)
    if not 0 <= args.rt_priority <= 99:
        raise InputError(f"--rt-priority: expected 0..99, got {args.rt_priority}")
    d = Daemon(cfg, case=args.case, trajectory=args.trajectory, reset_faults=args.reset_faults,
               duration=args.duration, log_dir=args.log_dir, rt_priority=args.rt_priority,
               cpus=set(args.cpu) if args.cpu else None, lock_memory=not args.no_mlock,
               collect_fraction=args.feedback_deadline,
               cpu_latency_us=None if args.cpu_latency_us < 0 else args.cpu_latency_us, control=args.control)
    try:
        rep = d.run()
    except RuntimeFault:
        print_report(d.report, law=cfg.controller.law)
        raise
    print_report(rep, law=cfg.controller.law)
    return 0


def print_report(rep, law: str, out=None) -> None:
    """Ticks, overruns, log files, timing and the Table 2 metrics of the tracking part of the run."""
    out = out or sys.stdout
    w = lambda s="": print(s, file=out, flush=True)  # noqa: E731
    w(f"state: {rep.state}" + (f" ({rep.reason})" if rep.reason else ""))
    w(f"ticks: {rep.ticks} executed, last tick {rep.last_tick}, {rep.overruns} overruns, "
      f"{rep.missed} missed ticks skipped, {rep.dropped_records} log records dropped")
    for f in rep.files:
        w(f"log: {f}")
    if not rep.files:
        return
    try:
        summary = summarize_log(rep.files, rep.stop_tick)
    except Exception as exc:
        w(f"metrics: unavailable ({exc})")
        return
    if summary is None:
        w("metrics: no tracking ticks logged")
        return
    timing, table = summary
    w(timing)
    w()
    w(table)


def summarize_log(files, stop_tick: int | None, seconds: float = REPORT_S):
    """(timing line, Table 2 markdown) over the ticks before ``stop_tick`` in the run's last ``seconds``
    (:func:`~stoftsmc_daemon.log.tail.read_tail`: a long run's log is not read whole at exit); None if
    there are none."""
    from ..control.metrics import markdown_table, tracking_metrics
    from ..log.schema import SATURATION_MASK
    from ..log.tail import read_tail

    c, config, whole = read_tail(list(files), seconds)
    sel = np.ones(len(c), bool) if stop_tick is None else c["tick"] < stop_tick
    if not sel.any():
        return None
    m = tracking_metrics(c["e1"][sel], c["tau"][sel], c["flags"][sel] & SATURATION_MASK)
    law = config.get("law", "controller")
    timing = ("timing (us, median / p99 / max): " + "; ".join(
        f"{name} {_pct(c[key][sel])}" for name, key in
        (("wake-up lateness", "wake_late_ns"), ("compute", "compute_ns"), ("feedback-to-setpoint", "latency_ns"))))
    timing += "\n" + torque_flags_line(c["flags"][sel])
    span = "" if whole else f" (the run's last {seconds:g} s)"
    if not whole:
        timing = f"figures of the run's last {seconds:g} s of log (a longer run is not read whole at exit):\n" + timing
    return timing, f"Table 2 metrics over {int(sel.sum())} tracking ticks{span}:\n" + markdown_table({law: m})


def torque_flags_line(flags) -> str:
    """Ticks whose torque the output stage cut: saturated (clipped to the torque limit) and rate
    limited (robot.torque_rate_limit), each with the joints (1-based) it happened on."""
    from ..log.schema import FLAG_RATE_LIMITED_SHIFT, N_JOINTS, SATURATION_MASK

    flags = np.asarray(flags, dtype=np.int64)
    parts = []
    for name, shift in (("saturated", 0), ("rate limited", FLAG_RATE_LIMITED_SHIFT)):
        bits = (flags >> shift) & SATURATION_MASK
        joints = [str(j + 1) for j in range(N_JOINTS) if ((bits >> j) & 1).any()]
        parts.append(f"{name} {int((bits != 0).sum())} ticks" + (f" (joints {', '.join(joints)})" if joints else ""))
    return "torque: " + ", ".join(parts)


def _pct(x) -> str:
    x = np.asarray(x, dtype=np.float64) / 1000.0
    return f"{np.median(x):.0f} / {np.percentile(x, 99):.0f} / {np.max(x):.0f}"
