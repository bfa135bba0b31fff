"""The daemon end to end: configs, ``stoftsmc simdrive`` + ``stoftsmc run`` processes, and checks
on their logs (tests/test_daemon_e2e.py, tests/test_fault_matrix.py, tests/vcan, tests/test_log_daemon.py)."""

from __future__ import annotations

import itertools
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from stoftsmc_daemon.config import load_config_data
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_FAULT, FLAG_OVERRUN
from stoftsmc_daemon.log.writer_main import writer_of

REPO = Path(__file__).resolve().parents[2]
# The pair's tick: 2 ms. These suites are about the daemon's pipeline (frames, faults, stops, the log,
# the command port), so they run PD + gravity on an arm the model knows exactly (no static error), as
# tests/test_fault_matrix.py does. In this 2-core VM's slow phase the two-process exchange of one tick
# (SYNC, six answers, six setpoints) took 500-900 us median, at or past the 0.6 ms feedback deadline of a
# 1 ms tick: in CI at 1 ms a quarter of the ticks overran and PD faulted on joint 6's speed limit in 4 of
# the suite's daemon runs. At 2 ms the same exchange has its deadline's room. The paper's 1 ms is run by
# `stoftsmc demo` and bench/demo_repeat.py, which print its timing; STOFTSMC_E2E_H=0.001 runs these at 1 ms.
E2E_H = float(os.environ.get("STOFTSMC_E2E_H", "0.002"))
# deg, max |e1| per joint over Case I (PD + gravity, the e2e law): 3x the largest of five host runs
# (three at h = 2 ms, two at 1 ms, 1-12 skipped ticks each): 0.148 / 0.171 / 0.167 / 0.350 /
# 0.160 / 0.335 deg; joint 6's figure moves with the host's stalls (0.219 deg in the calmer runs)
TRACKING_BOUND_DEG = np.array([0.44, 0.51, 0.50, 1.05, 0.48, 1.0])
IN_GUEST = os.environ.get("STOFTSMC_VCAN_IN_GUEST") == "1"
# s, imports (pinocchio, numba caches) + drive set-up: a loaded host, or the QEMU guest (10-20x slower)
START_TIMEOUT = 900.0 if IN_GUEST else 120.0
RUN_TIMEOUT = 1800.0 if IN_GUEST else 300.0
_groups = itertools.count(1)


# ---------------------------------------------------------------------- helpers (also used by tests/vcan)

# The QEMU guests (tests/vcan, tests/systemd) run Python 10-20x slower: ticks of 50-80 ms whose
# feedback often arrives a tick or more late. Their tests are about the protocol and the service's
# life cycle, not tracking, so they hold the pose with PD + gravity on soft gains (natural frequency
# ~3 rad/s per joint, ~0.25 rad per 80 ms tick), stable with feedback ticks late, on an arm the model
# knows exactly (gravity compensation exact, so the soft gains leave no static error), where the
# equivalent-control laws' hold diverged into the speed limit there.
SLOW_GUEST_HOLD = {
    "controller.law": "pd-gravity",
    "controller.gains": "guest-hold",
    "gains.guest-hold": {"pd": {"Kp": [30.0, 40.0, 10.0, 0.5, 0.5, 0.1], "Kd": [10.0, 12.0, 3.0, 0.1, 0.1, 0.02]}},
    "plant.mass_scale": 1.0,
    "plant.inertia_scale": 1.0,
}

def daemon_config(tmp_path: Path, *, h: float = E2E_H, interface: str = "localcan",
                  channels: tuple[str, str] | None = None, name: str = "e2e.yaml", **overrides) -> Path:
    """demo.yaml at tick ``h`` on fresh channels; ``overrides`` are dotted keys, e.g. {"safety.overrun_ticks": 5}."""
    d = load_config_data(REPO / "config" / "demo.yaml")
    base_h = d["h"]
    d["h"] = h
    # >= 10 ticks and >= 100 ms: this shared host stalls the pair for 30 ms and more now and then;
    # the silence test sets its own value and checks it exactly.
    d["safety"]["feedback_missing_ticks"] = max(10, round(0.1 / h))
    d["safety"]["overrun_ticks"] = max(int(d["safety"].get("overrun_ticks", 50)), round(0.2 / h))   # 200 ms
    # The drives' SYNC window (0x1007): 20 ticks and 100 ms, at least demo.yaml's, so a stall of the
    # host or the guest's slow tick is not a drive-side sync error (tests/test_simclock.py checks that one).
    d["bus"]["cia402"]["sync_window_ms"] = max(float(d["bus"]["cia402"]["sync_window_ms"]), 20 * h * 1000, 100.0)
    # The rigid, undelayed plant: the tracking bounds here are the daemon pipeline's. A loaded host's
    # stale ticks add a tick of delay now and then; on the realistic profile's one-tick drive delay
    # that makes two, where STO-FTSMC's loop radius is 1.12 (check-config [6], tests/test_delay.py).
    d["plant"]["profile"] = "ideal"
    d["controller"]["law"] = "pd-gravity"          # see E2E_H above; a test may name another
    d["plant"]["mass_scale"] = d["plant"]["inertia_scale"] = 1.0
    # These tests exercise the running loop; the start-up exchange check (tests/test_daemon_preflight.py)
    # would refuse the motion on a loaded shared host, whose exchange p99 exceeds the 0.6 h deadline.
    d["safety"]["start_exchange_check"] = False
    for gs in list(d["gains"]):
        g = d["gains"][gs]
        # L4's correction L4·x̃2 (eq. 12) is per tick, not per second: keep h·L4 as at demo.yaml's h,
        # or the observer's A (eq. 13) leaves the unit circle (measured offline at 10 ms with the
        # 1 kHz gains: 1171 deg error).
        if "L4" in g.get("sto", {}):           # a law's own set may leave the observer to `tuned`
            l4 = g["sto"]["L4"]
            g["sto"]["L4"] = [float(x) * min(1.0, base_h / h) for x in (l4 if isinstance(l4, list) else [l4] * 6)]
        for section in g.values():                    # every surface's 0 < h*C1 < 1 (eq. 21, 33),
            if not isinstance(section, dict) or "C1" not in section:   # whichever law's section has one
                continue
            c1 = section["C1"]
            c1 = c1 if isinstance(c1, list) else [c1] * 6
            section["C1"] = [min(float(x), 0.5 / h) for x in c1]
    if channels is None:
        k = next(_groups)
        if interface == "udp_multicast":
            # third octet from the pid, fourth from a counter: see tests/helpers/drive_rig.unique_groups
            j = 2 * (k % 127 + 1)
            channels = (f"239.75.{os.getpid() % 256}.{j}", f"239.75.{os.getpid() % 256}.{j + 1}")
        else:
            channels = (f"e2e{os.getpid()}-{k}-0", f"e2e{os.getpid()}-{k}-1")
    d["bus"]["interface"] = interface
    d["bus"]["channels"]["can0"]["channel"] = channels[0]
    d["bus"]["channels"]["can1"]["channel"] = channels[1]
    for key, value in overrides.items():
        node = d
        *path, last = key.split(".")
        for p in path:
            node = node[p]
        node[last] = value
    out = tmp_path / name
    out.write_text(yaml.safe_dump(d))
    return out


def _cli(*args) -> list[str]:
    return [sys.executable, "-m", "stoftsmc_daemon.cli", *map(str, args)]


def _env(**extra) -> dict:
    env = dict(os.environ, **extra)
    if IN_GUEST:
        # The guest's root fs is read-only, so numba cannot cache next to the sources; its /tmp is a
        # writable overlay (the run-in-guest script does not pass NUMBA_* through).
        env.setdefault("NUMBA_CACHE_DIR", "/tmp/stoftsmc-numba-cache")
    return env


class Sim:
    """``stoftsmc simdrive`` in its own process; waits for the ready line."""

    def __init__(self, config: Path, *options: str):
        self.proc = subprocess.Popen(_cli("simdrive", "--config", config, *options), cwd=REPO, env=_env(),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.monotonic()
        line = _readline(self.proc.stdout, START_TIMEOUT)
        self.start_s = time.monotonic() - t0
        if not line.startswith("simdrive: ready"):
            _, _, err = self.stop()
            raise RuntimeError(f"simdrive did not start within {self.start_s:.0f} s: {line!r} {err}")

    def stop(self) -> tuple[int, str, str]:
        if self.proc.returncode is not None:
            return self.proc.returncode, "", ""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err


def wait_for_state(sock: str, proc: subprocess.Popen, done, timeout: float = START_TIMEOUT) -> dict | None:
    """Ask the daemon's command port for ``state`` every 0.2 s until ``done(state)``, the daemon exits or
    ``timeout`` s pass; returns the last state answered (None: no answer yet)."""
    from stoftsmc_daemon.port.client import Client, RemoteError

    t_end = time.monotonic() + timeout
    state = None
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            with Client(sock, timeout=5) as c:
                state = c.call("state")
                if done(state):
                    break
        except (OSError, RemoteError):
            pass
        time.sleep(0.2)
    return state


def _readline(pipe, timeout: float) -> str:
    import select

    if select.select([pipe], [], [], timeout)[0]:
        return pipe.readline()
    return ""


class Notify:
    """An abstract-namespace datagram socket standing in for systemd's $NOTIFY_SOCKET."""

    def __init__(self):
        self.name = f"stoftsmc-e2e-{os.getpid()}-{next(_groups)}"
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + self.name)

    def wait_for(self, text: bytes, timeout: float) -> bool:
        self.sock.settimeout(timeout)
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            try:
                if text in self.sock.recv(4096):
                    return True
            except TimeoutError:
                return False
        return False


def start_daemon(config: Path, log_dir: Path, *options, notify: Notify | None = None) -> subprocess.Popen:
    if not {"--case", "--trajectory"} & set(map(str, options)):
        options = ("--case", "I", *options)     # these tests track Case I unless they name a reference
    env = _env()
    if notify is not None:
        env["NOTIFY_SOCKET"] = "@" + notify.name
    return subprocess.Popen(_cli("run", "--config", config, "--log-dir", log_dir, *options), cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(proc: subprocess.Popen, timeout: float = RUN_TIMEOUT) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"daemon did not finish in {timeout} s:\n{out}\n{err}")
    return proc.returncode, out, err


def run_pair(tmp_path: Path, config: Path, sim_options=(), run_options=()):
    """simdrive + daemon to completion: (exit code, stdout, stderr, LoggedRun)."""
    sim = Sim(config, *sim_options)
    try:
        code, out, err = finish(start_daemon(config, tmp_path / "logs", *run_options))
    finally:
        sim.stop()
    return code, out, err, read_run(code, out, err)


def read_run(code: int, out: str, err: str):
    """The run's log. A daemon that never reached RUN (no log path, or no tick logged) fails the test
    with the daemon's own last line, not a reader's traceback."""
    from stoftsmc_base.errors import LogFormatError

    last = err.strip().splitlines()[-1] if err.strip() else "(nothing on stderr)"
    files = [line[5:].strip() for line in out.splitlines() if line.startswith("log: ")]
    if not files:
        pytest.fail(f"the daemon did not reach RUN (exit {code}): {last}", pytrace=False)
    try:
        return read_log(files)
    except LogFormatError as exc:
        pytest.fail(f"the daemon did not reach RUN (exit {code}): {last} (log: {exc})", pytrace=False)


def log_files(stdout: str) -> list[str]:
    files = [line[5:].strip() for line in stdout.splitlines() if line.startswith("log: ")]
    assert files, f"no log path in the daemon's output:\n{stdout}"
    return files


def state_events(run) -> list[dict]:
    return [e for e in run.events if e["kind"] == "state"]


def check_records(run) -> dict:
    """One record per executed tick: ticks strictly increase, and a tick is skipped only right after
    an overrun (the loop skips ceil(lag/period) ticks, never bursts). Returns the counts."""
    c = run.cycles
    ticks = c["tick"]
    assert ticks[0] == 0
    d = np.diff(ticks)
    assert (d >= 1).all(), "ticks must strictly increase"
    jumps = np.nonzero(d > 1)[0]
    # FLAG_OVERRUN marks the first record after an overrun, i.e. the record after the gap.
    assert ((c["flags"][jumps + 1] & FLAG_OVERRUN) != 0).all(), "a gap in ticks without an overrun before it"
    assert np.allclose(c["t"], ticks * run.config["h"])
    return {"records": int(run.n), "skipped": int((d - 1).sum()),
            "overruns": int(((c["flags"] & FLAG_OVERRUN) != 0).sum())}


# What a host stall can end in (used by the vcan guest, whose stalls last many of its ticks): the arm
# driven too fast under torque held through the stall, or the stall itself lasting past a safety limit.
STALL_CAUSES = ("OVERSPEED", "FEEDBACK_MISSING", "OVERRUN")


def stall_fault(run, code: int, err: str) -> str | None:
    """Why the run is the simulated drive's known host-stall limit, or None if it is not exactly that.

    That is: exit 1, the fault's cause one of STALL_CAUSES, the fault's reason as the last stderr
    line, and ticks skipped after an overrun-flagged record at most ``safety.feedback_missing_ticks``
    ticks before the fault tick (the longest a stall's aftermath lasts before safety acts on it).
    Anything else (another cause, no skip before the fault, a skip long before it) is a real failure.
    """
    ev = state_events(run)
    if code != 1 or not ev or ev[-1]["data"]["state"] != "FAULT" or ev[-1]["data"]["cause"] not in STALL_CAUSES:
        return None
    lines = err.strip().splitlines()
    if not lines or ev[-1]["reason"].split(": ", 1)[-1] not in lines[-1]:
        return None
    c = run.cycles
    before = c["tick"] <= ev[-1]["tick"]
    gaps = np.nonzero(np.diff(c["tick"][before]) > 1)[0]
    if not len(gaps) or not (c["flags"][gaps + 1] & FLAG_OVERRUN).all():
        return None
    after_stall = int(c["tick"][before][gaps[-1] + 1])       # the first tick run after the last skip
    if ev[-1]["tick"] - after_stall > run.config["config"]["safety"]["feedback_missing_ticks"]:
        return None
    skipped = int((np.diff(c["tick"][before]) - 1).sum())
    return f"host stall: {skipped} ticks skipped after an overrun, then {ev[-1]['data']['cause']}: {lines[-1]}"


def drive_tick(run, i: int, event) -> int:
    """The simulated drive's plant tick (SYNC counter periods, what --inject-*@TICK counts) of record ``i``.

    Before the loop every SYNC is one period (enable and settle rounds); in it loop tick k is k
    periods after the first loop SYNC. ``event["data"]["sync"]`` is the SYNCs sent by record i,
    so the first loop SYNC is number sync - i (1-based) and plant tick sync - i - 1.
    """
    return int(event["data"]["sync"]) - i - 1 + int(run.cycles["tick"][i])


def fault_record(run) -> tuple[int, dict]:
    c = run.cycles
    idx = np.nonzero(c["flags"] & FLAG_FAULT)[0]
    assert len(idx) == 1 and idx[0] == run.n - 1, "exactly one fault record, the last one"
    i = int(idx[0])
    # Zero current to every drive in the tick the fault was seen.
    assert np.all(c["tau"][i] == 0.0) and np.all(c["current"][i] == 0.0)
    return i, {k: c[k][i] for k in ("tick", "t")}


def writer_of_daemon(pid: int) -> int:
    """The daemon's log writer: its child running ``stoftsmc_daemon.log.writer_main``."""
    writer = writer_of(pid)
    if writer is None:
        raise AssertionError(f"no log writer among the children of {pid}")
    return writer
