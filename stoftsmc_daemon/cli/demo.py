"""``stoftsmc demo``: simulated drives + the daemon on the built-in bus, then Table 2 and the figures.

Exactly what two shells would do by hand::

    stoftsmc simdrive --config config/demo.yaml
    stoftsmc run --config config/demo.yaml --duration 10

The bus is ``localcan``, this package's python-can interface between processes
(no CAN hardware, no kernel module); a config whose bus says ``socketcan`` (e.g.
vcan0/vcan1) or ``udp_multicast`` runs the same way on that bus. The simulated drive runs in its own session so a Ctrl-C at the
terminal reaches only the daemon, which stops in order; the demo then ends the
simulated drive. No process is left behind, whatever happens. The simulated drive's own
lines (its summary at the end: frames rejected, pauses between SYNCs) go to ``simdrive.log``
in the log folder.
"""

from __future__ import annotations

import argparse
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from stoftsmc_base.errors import DriveError, LogFormatError, RuntimeFault

from ..config import load_config, packaged_config

READY_TIMEOUT_S = 60.0       # simdrive imports pinocchio and numba: seconds on a loaded 2-core box
STOP_GRACE_S = 10.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=10.0, metavar="S", help="seconds of Case I (default %(default)s)")
    p.add_argument("--log-dir", default="demo-output", metavar="D",
                   help="folder for the log and the figures, created if missing (default %(default)s)")
    p.add_argument("--config", default=None, help="config with a bus section (default: the packaged demo.yaml)")
    p.add_argument("--case", default="I", choices=("I", "II", "III"), help="case to track (default I)")
    p.add_argument("--via-port", action="store_true",
                   help="drive the daemon through its command port: start holding, send the case as follow "
                        "waypoints, replace it mid-motion with move_to back to the start pose, hold, shut down; "
                        "prints each command's round trip, the figures mark when each motion took effect")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "stoftsmc_daemon.cli", *args]


def _stop(proc: subprocess.Popen | None, sig=signal.SIGTERM, grace: float = STOP_GRACE_S) -> None:
    """Signal ``proc`` and wait; SIGKILL after ``grace`` s. Never raises."""
    if proc is None or proc.poll() is not None:
        return
    try:
        proc.send_signal(sig)
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    except OSError:
        pass


def _wait_ready(sim: subprocess.Popen, stderr_file: Path) -> None:
    """Block until simdrive prints its ready line; DriveError with its stderr's last line if it dies first."""
    t_end = time.monotonic() + READY_TIMEOUT_S
    while time.monotonic() < t_end:
        if select.select([sim.stdout], [], [], 0.5)[0]:
            line = sim.stdout.readline()
            if line.startswith("simdrive: ready"):
                print(line.rstrip(), flush=True)
                return
            if not line and sim.poll() is not None:
                break
        elif sim.poll() is not None:
            break
    _stop(sim)
    err = stderr_file.read_text(errors="replace").strip().splitlines()
    why = err[-1] if err else f"no ready line within {READY_TIMEOUT_S:g} s"
    raise DriveError(f"simulated drive did not start: {why}")


def run(args: argparse.Namespace) -> int:
    config = Path(args.config) if args.config else packaged_config("demo.yaml")
    cfg = load_config(config)                     # bad config: one line, exit 2, before any process starts
    out_dir = Path(args.log_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sim = daemon = None
    sim_log = None
    forward = {}

    def relay(signum, _frame):
        # A signal for the demo is a stop request for the daemon (which then stops in order).
        if daemon is not None and daemon.poll() is None:
            daemon.send_signal(signum)

    try:
        print(f"demo: {cfg.bus.interface} bus {', '.join(c.channel for c in cfg.bus.channels)}; "
              f"config {config}", flush=True)
        # Its stderr goes to a file: a pipe nobody reads fills (64 KiB) and then blocks the drives mid-run.
        sim_log = open(out_dir / "simdrive.log", "w")      # noqa: SIM115 - open for the process's life
        sim = subprocess.Popen(_cli("simdrive", "--config", str(config), "--case", args.case, "--once"),
                               stdout=subprocess.PIPE, stderr=sim_log, text=True, start_new_session=True)
        _wait_ready(sim, out_dir / "simdrive.log")
        sock = str(out_dir.resolve() / "demo.sock")
        how = (["--control", sock] if args.via_port else
               ["--duration", f"{args.duration:g}", "--case", args.case])
        daemon = subprocess.Popen(_cli("run", "--config", str(config), "--log-dir", str(out_dir), *how),
                                  stdout=subprocess.PIPE, text=True)
        for s in (signal.SIGINT, signal.SIGTERM):
            forward[s] = signal.signal(s, relay)
        commands: list[dict] = []
        if args.via_port:
            from .demo_port import drive
            try:
                commands = drive(sock, cfg, args.case, args.duration)
            except (RuntimeError, OSError) as exc:
                print(f"demo: the command session failed: {exc}", flush=True)
                _stop(daemon)
        files = []
        for line in daemon.stdout:
            print(line.rstrip(), flush=True)
            if line.startswith("log: "):
                files.append(line[5:].strip())
        code = daemon.wait()
    finally:
        for s, h in forward.items():
            signal.signal(s, h)
        _stop(daemon, signal.SIGINT)
        _stop(sim)
        if sim_log is not None:
            sim_log.close()
    if files:
        from .demo_port import marks
        try:
            for p in _figures(files, out_dir, args.case, cfg.h, marks(commands, cfg.h)):
                print(f"figure: {p}", flush=True)
        except LogFormatError:
            if code == 0:
                raise
            # the daemon stopped before its first tick (it refused the motion): no figures to draw
    if code != 0:
        raise RuntimeFault(f"the daemon exited with code {code} (its reason is above)")
    return 0


def _figures(files: list[str], out_dir: Path, case: str, h: float, command_marks=()) -> list[Path]:
    """The paper's figure set from the daemon's log (tracking error, disturbance estimate, torque),
    host stalls shaded; first the run's tick timing (:mod:`..tick_report`)."""
    from ..log import read_log
    from ..plots import write_figures
    from ..replay_check import logged_model
    from ..tick_report import stall_spans, tick_report

    run = read_log(files)
    c = run.cycles
    print(tick_report(c).line(), flush=True)
    law = run.config.get("law", "controller")
    _, model = logged_model(run.config)       # the law's own M(q): the logged URDF and armature
    # Disturbance estimate in torque units: M(q)·z3 (z3 estimates d of eq. 3 in rad/s²).
    tau_d_hat = np.array([model.mass_matrix(q) @ z for q, z in zip(c["q"], c["z3"])]) if run.n else None
    runs = {law: SimpleNamespace(t=c["t"], e1=c["e1"], tau=c["tau"], tau_d_hat=tau_d_hat, stalls=stall_spans(c, h),
                                 marks=list(command_marks))}
    return write_figures(runs, out_dir, case)
