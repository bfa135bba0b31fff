"""End to end: ``stoftsmc simdrive`` and ``stoftsmc run`` as two processes on the host's built-in bus.

Bus: ``localcan`` (the built-in bus), two channels of three drives (demo.yaml's layout), on
channel names unique to this test process. Tick: ``E2E_H``, 2 ms (env ``STOFTSMC_E2E_H``:
0.001 runs the paper's 1 ms; the vcan guest tests pass their own, slower tick). Assertions are on behaviour and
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

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from stoftsmc_daemon.config import load_config, load_config_data
from stoftsmc_daemon.log.schema import FLAG_FAULT, FLAG_OVERRUN, FLAG_STALE_FEEDBACK, FLAG_STOP_RAMP
from tests.helpers.daemon_run import (
    E2E_H,
    REPO,
    START_TIMEOUT,
    TRACKING_BOUND_DEG,
    Notify,
    Sim,
    _cli,
    check_records,
    daemon_config,
    drive_tick,
    fault_record,
    finish,
    read_run,
    run_pair,
    stall_fault,
    start_daemon,
    state_events,
)

# ---------------------------------------------------------------------- tests

def test_demo_config_is_ur5_plus_a_bus():
    """demo.yaml takes robot, plant and cases from ur5.yaml (`base`); its gain sets are ur5.yaml's, and
    the laws' own sets for its drives' delay (`tuned-<law>`).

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
    from stoftsmc_daemon.control.laws import LAWS

    for name, gains in demo["gains"].items():
        if name in ur5["gains"]:
            assert gains == ur5["gains"][name], f"config/demo.yaml gains.{name}: out of sync with config/ur5.yaml"
        else:       # a law's own set for the drives' 1-tick delay: <a set of ur5.yaml>-<a registered law>
            base, _, law = name.partition("-")
            assert base in ur5["gains"] and law in LAWS, f"config/demo.yaml gains.{name}: not <a ur5.yaml set>-<law>"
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
    assert (maxe < TRACKING_BOUND_DEG).all(), f"tracking error {maxe} deg above {TRACKING_BOUND_DEG} deg (per joint)"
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
    # the daemon's own log with one value of one block changed (one ulp of tau) fails, naming it
    # (a record before any stop or fault: tau is compared on those)
    from tests.helpers.tamper import block_value, tamper

    i = min(300, run.n // 2)
    assert not run.cycles["flags"][i] & (FLAG_STOP_RAMP | FLAG_FAULT)
    k = int(run.cycles["tick"][i])
    edit = block_value(k, "tau", 0, lambda v: np.nextafter(v, np.inf))
    tamper(run.files[0], tmp_path / "tampered.mcap", edit)
    assert edit.done == [k]
    res = subprocess.run(_cli("replay", tmp_path / "tampered.mcap", "--check"), cwd=REPO, capture_output=True,
                         text=True)
    assert res.returncode == 1, res.stdout
    tampered = float(np.nextafter(run.cycles["tau"][i, 0], np.inf))
    assert res.stderr.strip().splitlines()[-1].startswith(f"replay --check: MISMATCH at tick {k} field tau[0]: "
                                                          f"logged {tampered!r}, "
                                                          f"re-run {float(run.cycles['tau'][i, 0])!r}"), res.stderr
    assert code == 0, err


@pytest.mark.slow
def test_silenced_drive_faults_after_n_ticks_with_zero_current(tmp_path):
    n_missing = 50    # 50 ms: this host stalls the pair for 5 ms and more, which would fault another drive first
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
    # PD + gravity: the shipped law ends in an overspeed fault when a loaded host keeps feedback stale
    # (tests/test_fault_matrix.py); this test is about the dead drive's detection
    config = daemon_config(tmp_path, **{"controller.law": "pd-gravity"})
    code, _out, err, run = run_pair(tmp_path, config, sim_options=("--exit-at", "200"), run_options=("--duration", 10))
    assert code == 1
    assert "no feedback" in err.strip().splitlines()[-1]
    _i, rec = fault_record(run)
    fault = state_events(run)[-1]
    print(f"simdrive killed at its tick 200: fault at daemon tick {rec['tick']}, "
          f"{fault['data']['sync'] - 200} SYNCs later")
    assert fault["data"]["cause"] == "FEEDBACK_MISSING"
    # after feedback_missing_ticks records without feedback (the stale run ending in the fault: at least
    # that many), and within that + 2 records of the first SYNC at the drive's tick 200 (it may die a
    # SYNC or two before: it answers a SYNC before moving its arm over the next period)
    n_missing = run.config["config"]["safety"]["feedback_missing_ticks"]
    flags = run.cycles["flags"]
    s0 = _i
    while s0 > 0 and flags[s0 - 1] & FLAG_STALE_FEEDBACK:
        s0 -= 1
    sync0 = int(state_events(run)[0]["data"]["sync"])
    first = int(np.argmax(sync0 + run.cycles["tick"] >= 200))
    assert _i - s0 + 1 >= n_missing and _i - first + 1 <= n_missing + 2, (s0, first, _i, n_missing)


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
    run = read_run(code, out, err)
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
    # where the hold left it: PD + gravity's hold, measured 0.0125 deg (the hold's 0.5 s ran out before
    # stop_hold_tolerance); at most 3x that
    assert np.degrees(np.abs(c["e1"][ramp])).max() <= 0.04
    # |tau| shrinks over the ramp (the hold law's own torque times a falling scale)
    assert np.abs(c["tau"][ramp][-2]).max() < np.abs(c["tau"][ramp][0]).max() + 1e-9


@pytest.mark.slow
def test_sigkill_daemon_drives_stop_on_heartbeat_timeout(tmp_path):
    """SIGKILL leaves no chance to clean up: the drives' heartbeat consumer (0x1016, set in configure) must
    fault them (EMCY 0x8130, torque off) within heartbeat_consumer_ms."""
    import can

    config = daemon_config(tmp_path, **{"controller.law": "pd-gravity"})     # as above: not an overspeed first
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
    # not before the consumer time: the master's last heartbeat went out at most one producer time
    # before the kill (the upper bound is the drives' own clock; 10 s above is a timeout, not a bound)
    assert min(faulted.values()) >= (timeout_ms - cfg["bus"]["heartbeat_producer_ms"]) / 1000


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
    # tracking error, control input, and the disturbance estimate for a law with an observer
    from stoftsmc_daemon.control.laws import LAWS
    law = yaml.safe_load(config.read_text())["controller"]["law"]
    assert len(figs) == (3 if LAWS[law].has_observer else 2) and all(Path(f).stat().st_size > 0 for f in figs)
    logs = [line[5:] for line in res.stdout.splitlines() if line.startswith("log: ")]
    assert logs and Path(logs[0]).exists()
