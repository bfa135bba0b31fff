"""End to end: ``stoftsmc simdrive`` and ``stoftsmc run`` as two processes on the host's built-in bus.

Bus: ``localcan`` (the built-in bus), two channels of three drives (demo.yaml's layout), on
channel names unique to this test process. Tick: ``E2E_H``, 1 ms (env ``STOFTSMC_E2E_H``;
the vcan guest tests pass their own, slower tick). Assertions are on behaviour and
counts (records, flags, states, frames' effects), never on timing: a loaded host may skip
ticks, and every skip must be explained by an overrun flag. The gain set is ur5.yaml's
``tuned``; at a tick slower than 1 ms C1 is capped at 0.5/h (the paper's condition
0 < h·C1 < 1) and L4 scaled by 1 ms/h (see :func:`daemon_config`).

Why these runs once faulted on overspeed under load (at 10 ms): feedback one tick late
(stale, or skipped ticks) with the paper's λ = 0 puts the e2 loop on the unit circle
(s(k+1) = s(k) − s(k−1), roots e^{±jπ/3}); shipped λ = 0.9 pulls them to 0.997 at one
tick late. And the simulated drive stepped its plant one h per SYNC received, so after a
stall the reference jumped ahead of the arm; it now steps the periods the SYNC counter says.

Each test prints its detection figures; run with ``-s`` to see them.
"""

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

from stoftsmc_daemon.config import load_config, load_config_data
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_FAULT, FLAG_OVERRUN, FLAG_STALE_FEEDBACK, FLAG_STOP_RAMP

REPO = Path(__file__).resolve().parent.parent
E2E_H = float(os.environ.get("STOFTSMC_E2E_H", "0.001"))
TRACKING_BOUND_DEG = 1.0   # max |e1| over Case I, every joint (offline sim: 0.018 deg at 1 ms, 0.12 at 10 ms)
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
    # >= 10 ticks and >= 30 ms (demo.yaml's): a loaded shared host can miss a few feedback
    # deadlines in a row; the silence test sets its own value and checks it exactly.
    d["safety"]["feedback_missing_ticks"] = max(10, round(0.03 / h))
    # The drives' SYNC window (0x1007): 20 ticks, at least demo.yaml's, so a stall of the guest's slow
    # tick is not a drive-side sync error (tests/test_simclock.py checks that one).
    d["bus"]["cia402"]["sync_window_ms"] = max(float(d["bus"]["cia402"]["sync_window_ms"]), 20 * h * 1000)
    # The rigid, undelayed plant: the tracking bounds here are the daemon pipeline's. A loaded host's
    # stale ticks add a tick of delay now and then; on the realistic profile's one-tick drive delay
    # that makes two, where STO-FTSMC's loop radius is 1.12 (check-config [6], tests/test_delay.py).
    d["plant"]["profile"] = "ideal"
    # These tests exercise the running loop; the start-up exchange check (tests/test_daemon_preflight.py)
    # would refuse the motion on a loaded shared host, whose exchange p99 exceeds the 0.6 h deadline.
    d["safety"]["start_exchange_check"] = False
    for gs in list(d["gains"]):
        g = d["gains"][gs]
        # L4's correction L4·x̃2 (eq. 12) is per tick, not per second: keep h·L4 as at demo.yaml's h,
        # or the observer's A (eq. 13) leaves the unit circle (measured offline at 10 ms with the
        # 1 kHz gains: 1171 deg error).
        l4 = g["sto"]["L4"]
        g["sto"]["L4"] = [float(x) * min(1.0, base_h / h) for x in (l4 if isinstance(l4, list) else [l4] * 6)]
        for law in ("ftsmc", "lsmc"):
            c1 = g[law]["C1"]
            c1 = c1 if isinstance(c1, list) else [c1] * 6
            g[law]["C1"] = [min(float(x), 0.5 / h) for x in c1]
    if channels is None:
        k = next(_groups)
        if interface == "udp_multicast":
            # third octet from the pid, fourth from a counter: see tests/test_drivers_support.unique_groups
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
    return code, out, err, read_log(log_files(out))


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
    return {"records": int(run.n), "skipped": int((d - 1).sum()), "overruns": int(((c["flags"] & FLAG_OVERRUN) != 0).sum())}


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


# ---------------------------------------------------------------------- tests

def test_demo_config_is_ur5_plus_a_bus():
    """demo.yaml takes robot, plant and cases from ur5.yaml (`base`); its gain sets are ur5.yaml's.

    One difference: the law's model has the drives' rotor inertia (robot.armature), the values
    the simulated plant has (plant.motor_inertia), as a deployment enters its drives' catalogue values.
    """
    ur5 = load_config_data(REPO / "config" / "ur5.yaml")
    raw = yaml.safe_load((REPO / "config" / "demo.yaml").read_text())
    demo = load_config_data(REPO / "config" / "demo.yaml")
    assert raw["base"] == "ur5.yaml" and not {"plant", "cases"} & set(raw) and set(raw["robot"]) == {"armature"}
    assert ur5["robot"]["armature"] is None and demo["robot"]["armature"] == ur5["plant"]["motor_inertia"]
    for key in ("plant", "cases", "seed"):
        assert demo[key] == ur5[key]
    assert {k: v for k, v in demo["robot"].items() if k != "armature"} == \
        {k: v for k, v in ur5["robot"].items() if k != "armature"}
    for name, gains in demo["gains"].items():
        assert gains == ur5["gains"][name], f"config/demo.yaml gains.{name}: out of sync with config/ur5.yaml"
    assert demo["bus"]["interface"] == "localcan" and len(demo["bus"]["drives"]) == 6
    load_config(REPO / "config" / "demo.yaml")  # and it validates


def test_stall_fault_names_only_a_stall_cause_after_skipped_ticks():
    from types import SimpleNamespace

    def run(ticks, flags, cause):
        ev = [{"kind": "state", "tick": 0, "reason": "RUN: drives enabled", "data": {"state": "RUN"}},
              {"kind": "state", "tick": ticks[-1], "reason": "FAULT: joint 1 at 4 rad/s over its speed limit",
               "data": {"state": "FAULT", "cause": cause}}]
        return SimpleNamespace(cycles={"tick": np.array(ticks), "flags": np.array(flags)}, events=ev,
                               config={"config": {"safety": {"feedback_missing_ticks": 3}}})

    err = "stoftsmc run: joint 1 at 4 rad/s over its speed limit\n"
    stalled = run([0, 1, 2, 5, 6], [0, 0, 0, FLAG_OVERRUN, FLAG_FAULT], "OVERSPEED")
    assert stall_fault(stalled, 1, err).startswith("host stall: 2 ticks skipped after an overrun, then OVERSPEED")
    assert stall_fault(stalled, 0, err) is None                                  # not a fault exit
    assert stall_fault(stalled, 1, "stoftsmc run: something else\n") is None      # another reason printed
    assert stall_fault(run([0, 1, 2, 5, 6], [0, 0, 0, FLAG_OVERRUN, FLAG_FAULT], "DRIVE_FAULT"), 1, err) is None
    assert stall_fault(run([0, 1, 2, 3, 4], [0, 0, 0, 0, FLAG_FAULT], "OVERSPEED"), 1, err) is None  # no skip
    # the last skip 3 ticks before the fault (feedback_missing_ticks 3) still counts; 4 ticks before, not
    near = run([0, 1, 4, 5, 6, 7], [0, 0, FLAG_OVERRUN, 0, 0, FLAG_FAULT], "OVERSPEED")
    far = run([0, 1, 4, 5, 6, 7, 8], [0, 0, FLAG_OVERRUN, 0, 0, 0, FLAG_FAULT], "OVERSPEED")
    assert stall_fault(near, 1, err) is not None and stall_fault(far, 1, err) is None


@pytest.mark.slow
def test_tracking_case_i_one_record_per_tick(tmp_path):
    duration = 4.0
    config = daemon_config(tmp_path)
    code, out, err, run = run_pair(tmp_path, config, run_options=("--duration", duration))
    print(out, err)
    counts = check_records(run)
    assert code == 0, err
    states = [e["data"]["state"] for e in state_events(run)]
    assert states == ["RUN", "STOPPING", "STOPPED"]
    stop_tick = state_events(run)[1]["tick"]
    c = run.cycles
    sel = c["tick"] < stop_tick
    maxe = np.degrees(np.abs(c["e1"][sel])).max(axis=0)
    print(f"h = {E2E_H * 1e3:g} ms: {counts}; max |e1| per joint (deg) {np.round(maxe, 4)}; "
          f"stale-feedback ticks {int(((c['flags'] & FLAG_STALE_FEEDBACK) != 0).sum())}")
    assert (maxe < TRACKING_BOUND_DEG).all(), f"tracking error {maxe} deg above {TRACKING_BOUND_DEG} deg"
    assert stop_tick >= round(duration / E2E_H) - 1
    assert "Table 2 metrics" in out and "MAXE" in out
    # the stop ramp ended at zero torque
    assert np.all(c["tau"][-1] == 0.0)


@pytest.mark.slow
def test_replay_check_passes_on_the_daemons_log(tmp_path):
    config = daemon_config(tmp_path)
    code, _out, err, run = run_pair(tmp_path, config, run_options=("--duration", 1.0))
    counts = check_records(run)
    # The log must re-run bit for bit whatever ended the run (replay stops at a fault tick).
    res = subprocess.run(_cli("replay", run.files[0], "--check"), cwd=REPO, capture_output=True, text=True)
    print(res.stdout, res.stderr)
    assert res.returncode == 0, res.stderr
    print(counts)
    assert code == 0, err


@pytest.mark.slow
def test_silenced_drive_faults_after_n_ticks_with_zero_current(tmp_path):
    n_missing = 5
    config = daemon_config(tmp_path, **{"safety.feedback_missing_ticks": n_missing})
    code, _out, err, run = run_pair(tmp_path, config, sim_options=("--silence", "can1:2@150"),
                                   run_options=("--duration", 10))
    assert code == 1
    assert "no feedback from joint 5" in err.strip().splitlines()[-1]
    i, rec = fault_record(run)
    flags = run.cycles["flags"]
    stale_before = 0
    while i - 1 - stale_before >= 0 and flags[i - 1 - stale_before] & FLAG_STALE_FEEDBACK:
        stale_before += 1
    fault = state_events(run)[-1]
    print(f"silence: fault at tick {rec['tick']}, {stale_before + 1} stale records before it incl. the fault "
          f"(limit {n_missing})")
    assert fault["data"]["cause"] == "FEEDBACK_MISSING"
    # One SYNC per executed tick: the n-th record (SYNC) in a row without the drive's feedback is the
    # fault. (The silence starts at the drive's plant tick 150, which after skipped ticks is an earlier
    # SYNC than the 151st: the SYNC counter says how many periods passed.)
    assert stale_before + 1 == n_missing and flags[i] & FLAG_STALE_FEEDBACK


@pytest.mark.slow
def test_killed_simulated_drive_faults(tmp_path):
    config = daemon_config(tmp_path)
    code, _out, err, run = run_pair(tmp_path, config, sim_options=("--exit-at", "200"), run_options=("--duration", 10))
    assert code == 1
    assert "no feedback" in err.strip().splitlines()[-1]
    _i, rec = fault_record(run)
    fault = state_events(run)[-1]
    print(f"simdrive killed at its tick 200: fault at daemon tick {rec['tick']}, "
          f"{fault['data']['sync'] - 200} SYNCs later")
    assert fault["data"]["cause"] == "FEEDBACK_MISSING"


@pytest.mark.slow
def test_emcy_faults_in_the_tick_it_arrives(tmp_path):
    config = daemon_config(tmp_path)
    code, _out, err, run = run_pair(tmp_path, config, sim_options=("--inject-emcy", "can0:2@120=0x4310"),
                                   run_options=("--duration", 10))
    assert code == 1
    last = err.strip().splitlines()[-1]
    assert "EMCY" in last and "0x4310" in last and "node 2 on can0" in last
    i, rec = fault_record(run)
    fault = state_events(run)[-1]
    delay = drive_tick(run, i, fault) - 120
    print(f"EMCY at drive tick 120: fault at daemon tick {rec['tick']}, {delay} ticks later ({fault['reason']})")
    assert fault["data"]["cause"] == "DRIVE_FAULT"
    assert delay == 0, "the EMCY is sent before the TPDOs of the same SYNC: it must be seen in that tick"


@pytest.mark.slow
def test_soft_limit_faults(tmp_path):
    # Case I moves joint 1 by up to 2 x 0.5 rad from 0; a soft upper limit of 0.05 rad is left early.
    config = daemon_config(tmp_path, **{"robot.soft_lower": [-0.05, -6.3, -3.2, -6.3, -6.3, -6.3],
                                        "robot.soft_upper": [0.05, 6.3, 3.2, 6.3, 6.3, 6.3]})
    code, _out, err, run = run_pair(tmp_path, config, run_options=("--duration", 10))
    assert code == 1
    assert "soft limits" in err.strip().splitlines()[-1]
    i, rec = fault_record(run)
    q = run.cycles["q"][:, 0]
    first_out = int(np.argmax(np.abs(q) > 0.05))
    print(f"soft limit: joint 1 first outside at record {first_out} (q = {q[first_out]:.4f} rad), "
          f"fault record {i} (tick {rec['tick']})")
    assert first_out == i, "the fault must be raised in the first tick outside the limits"
    assert state_events(run)[-1]["data"]["cause"] == "SOFT_LIMIT"


@pytest.mark.slow
def test_sigterm_ramps_to_zero_and_exits_0(tmp_path):
    config = daemon_config(tmp_path)
    sim = Sim(config)
    notify = Notify()
    try:
        proc = start_daemon(config, tmp_path / "logs", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert notify.wait_for(b"STOPPING=1", 30)
        code, out, err = finish(proc)
    finally:
        sim.stop()
    assert code == 0, err
    run = read_log(log_files(out))
    check_records(run)
    ev = state_events(run)
    assert [e["data"]["state"] for e in ev] == ["RUN", "STOPPING", "STOPPED"]
    assert "SIGTERM" in ev[1]["reason"]
    c = run.cycles
    ramp = c["flags"] & FLAG_STOP_RAMP != 0     # after the hold and the brakes' engage time
    expect = round(0.2 / E2E_H)
    print(f"SIGTERM at tick {ev[1]['tick']}: stop over {ev[2]['tick'] - ev[1]['tick'] + 1} ticks, ramp "
          f"{int(ramp.sum())} ticks (stop_ramp_s 0.2 s = {expect} ticks), last tau {c['tau'][-1]}")
    assert int(ramp.sum()) == expect and ramp[-expect:].all()
    assert np.all(c["tau"][-1] == 0.0)
    assert np.ptp(c["q"][ramp], axis=0).max() == 0.0      # the brakes hold: not one count of motion
    assert np.degrees(np.abs(c["e1"][ramp])).max() <= 0.01  # where the hold left it (issue bound: 0.01 deg)
    # |tau| shrinks over the ramp (the hold law's own torque times a falling scale)
    assert np.abs(c["tau"][ramp][-2]).max() < np.abs(c["tau"][ramp][0]).max() + 1e-9


@pytest.mark.slow
def test_sigkill_daemon_drives_stop_on_heartbeat_timeout(tmp_path):
    """SIGKILL leaves no chance to clean up: the drives' heartbeat consumer (0x1016, set in configure) must
    fault them (EMCY 0x8130, torque off) within heartbeat_consumer_ms."""
    import can

    config = daemon_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    timeout_ms = cfg["bus"]["heartbeat_consumer_ms"]
    sim = Sim(config)
    notify = Notify()
    sniffers = [can.Bus(interface=cfg["bus"]["interface"], channel=ch["channel"])
                for ch in cfg["bus"]["channels"].values()]
    try:
        proc = start_daemon(config, tmp_path / "logs", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        time.sleep(0.5)
        for b in sniffers:          # forget the traffic so far
            while b.recv(0.0) is not None:
                pass
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        proc.communicate()
        faulted: dict[tuple[int, int], float] = {}
        t_end = t_kill + 10.0
        while len(faulted) < 6 and time.monotonic() < t_end:
            # drain each sniffer, not one frame per bus per pass: at 1 kHz the last ticks before the kill
            # leave hundreds of frames queued, and reading them one per 50 ms delays the EMCYs by seconds
            for i, b in enumerate(sniffers):
                while (msg := b.recv(0.0)) is not None:
                    if 0x081 <= msg.arbitration_id <= 0x0FF and msg.data[:2] == b"\x30\x81":
                        faulted.setdefault((i, msg.arbitration_id - 0x80), time.monotonic() - t_kill)
            time.sleep(0.005)
        sim.stop()
    finally:
        for b in sniffers:
            b.shutdown()
        sim.stop()
    print(f"SIGKILL: heartbeat-loss EMCY 0x8130 from {len(faulted)} drives after "
          f"{sorted(round(v * 1e3) for v in faulted.values())} ms (consumer timeout {timeout_ms} ms)")
    assert len(faulted) == 6
    assert max(faulted.values()) < timeout_ms / 1000 + 2.0   # + generous slack for a loaded host


def test_bad_bus_is_one_clear_line(tmp_path):
    config = daemon_config(tmp_path, **{"bus.interface": "socketcan"}, channels=("nosuchcan0", "nosuchcan1"))
    res = subprocess.run(_cli("run", "--config", config, "--log-dir", tmp_path / "logs", "--duration", 1),
                         cwd=REPO, capture_output=True, text=True, timeout=START_TIMEOUT)
    assert res.returncode == 1
    last = res.stderr.strip().splitlines()[-1]
    print(last)
    assert last.startswith("stoftsmc run: ") and "nosuchcan0" in last


def test_demo_reports_a_missing_bus_clearly(tmp_path):
    config = daemon_config(tmp_path, **{"bus.interface": "socketcan"}, channels=("nosuchcan0", "nosuchcan1"))
    res = subprocess.run(_cli("demo", "--config", config, "--log-dir", tmp_path / "out", "--duration", 1),
                         cwd=REPO, capture_output=True, text=True, timeout=START_TIMEOUT)
    assert res.returncode == 1
    last = res.stderr.strip().splitlines()[-1]
    print(last)
    assert "simulated drive did not start" in last and "nosuchcan0" in last


@pytest.mark.slow
def test_demo_command_end_to_end(tmp_path):
    config = daemon_config(tmp_path)
    res = subprocess.run(_cli("demo", "--config", config, "--log-dir", tmp_path / "out", "--duration", 2),
                         cwd=REPO, capture_output=True, text=True, timeout=600)
    print(res.stdout, res.stderr)
    assert res.returncode == 0, res.stderr
    assert "Table 2 metrics" in res.stdout
    figs = [line.split(": ", 1)[1] for line in res.stdout.splitlines() if line.startswith("figure: ")]
    assert len(figs) == 3 and all(Path(f).stat().st_size > 0 for f in figs)
    logs = [line[5:] for line in res.stdout.splitlines() if line.startswith("log: ")]
    assert logs and Path(logs[0]).exists()
