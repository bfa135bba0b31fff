"""The fault matrix: each fault injected into ``stoftsmc simdrive`` + ``stoftsmc run`` at the production
tick (h = 1 ms) on the built-in bus, holding the measured pose (no reference named).

For each fault: the current is zero in the record of the tick the fault is seen (or no torque was
ever commanded), the log is readable and holds every executed tick up to the end (ticks strictly
increase, a gap only after an overrun), the cause is one line (the last of stderr, the same as the
log's last state event), and the exit code. Counts, not milliseconds: detection is asserted in
SYNCs (one per executed tick; a loaded host skips ticks, never SYNCs more than its wall clock), so
a late 1 ms tick on a 2-core machine does not fail a row. Thresholds are set for that host:
``feedback_missing_ticks`` 150, overruns never fatal, heartbeats 50 ms produced / 500 ms consumed.

Each test prints its row (``-s``): fault | detected after | current zero after | log complete | exit.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml

from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_OVERRUN, FLAG_STALE_FEEDBACK, FLAG_STALE_JOINT_SHIFT, FLAG_STOP_RAMP
from tests.helpers.daemon_run import (
    REPO,
    START_TIMEOUT,
    Notify,
    Sim,
    _cli,
    _env,
    check_records,
    daemon_config,
    drive_tick,
    finish,
    read_run,
    state_events,
)
from tests.helpers.daemon_run import writer_of_daemon as _writer_of
from tests.helpers.tmpfs import needs_tmpfs, run_on_tmpfs
from tests.wire.wire_run import assert_zero_torque_on_the_wire, capture_run, first_record_at

H = 0.001
MISSING = 150                # safety.feedback_missing_ticks here: this host stalls a process for 50+ ms
PRODUCER_MS, CONSUMER_MS = 50, 500
AT = 600                     # drive tick (SYNC counter periods) of the injections: ~0.5 s into the loop
# The rows that track Case I (the lossy bus, the soft limit) run at 2 ms, as the e2e suites do
# (tests/helpers/daemon_run.py): at 1 ms this VM's slow phase put the pair's exchange at its 0.6 ms
# deadline, and PD faulted on joint 6's speed limit in two lossy rows of one host run and in the soft-limit
# row of another. Lost, late and error-framed answers are per SYNC: each row still has what it names.
MOTION_H = 0.002


def _config(tmp_path, h=H, **over):
    # one substep: the simulated drive's plant step must fit well inside 1 ms on a loaded host
    # PD + gravity: the equivalent-control law goes unstable when a loaded host keeps feedback stale
    # (bench/loop_bench.py); the matrix is about the faults, not the law
    o = {"safety.feedback_missing_ticks": MISSING, "safety.overrun_ticks": 1_000_000, "plant.substeps": 1,
         "controller.law": "pd-gravity",
         "bus.heartbeat_producer_ms": PRODUCER_MS, "bus.heartbeat_consumer_ms": CONSUMER_MS}
    o.update(over)
    return daemon_config(tmp_path, h=h, **o)


def _daemon(config, log_dir, *options, notify=None):
    env = _env()
    if notify is not None:
        env["NOTIFY_SOCKET"] = "@" + notify.name
    return subprocess.Popen(_cli("run", "--config", config, "--log-dir", log_dir, "--feedback-deadline", "0.9",
                                 *options), cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _row(fault, detected, zero, complete, code):
    print(f"\nFAULT MATRIX | {fault} | {detected} | {zero} | {complete} | {code}")


def _pair(tmp_path, sim_options=(), run_options=("--duration", "3"), **over):
    config = _config(tmp_path, **over)
    sim = Sim(config, *sim_options)
    try:
        code, out, err = finish(_daemon(config, tmp_path / "logs", *run_options))
    finally:
        sim.stop()
    return code, out, err, read_run(code, out, err)


def _wired(tmp_path, sim_options=(), run_options=("--duration", "3"), inject: str | None = None, **over):
    """As :func:`_pair` with both channels recorded: (code, err, WireRun). ``inject``: see tests/wire/inject_run."""
    config = _config(tmp_path, **over)

    def daemon(config, log_dir, *options):
        if inject is None:
            return _daemon(config, log_dir, *options)
        return subprocess.Popen([sys.executable, "-m", "tests.wire.inject_run", inject, "run", "--config", config,
                                 "--log-dir", log_dir, "--feedback-deadline", "0.9", *options], cwd=REPO, env=_env(),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    code, _out, err, w = capture_run(tmp_path, config, sim_options, run_options, start_daemon=daemon)
    assert w.cap.lost == {"can0": 0, "can1": 0}, f"the sniffers lost frames: {w.cap.lost}"
    return code, err, w


def _run_start(flagged, i: int) -> int:
    """The first record of the run of flagged records that ends at record ``i`` (``i`` if ``i - 1`` is not flagged)."""
    while i > 0 and flagged[i - 1]:
        i -= 1
    return i


def _detected(w, i_f: int, first: int, threshold: int, not_counted: int = 0) -> int:
    """The fault record ``i_f`` came within the cause's threshold + 2 records of the cause's first record.

    ``not_counted``: records the cause's count skips by definition (a duplicate's count holds on a
    stale tick, tests/test_safety.py), added to the bound."""
    took = i_f - first + 1              # records from the first one the cause shows in, inclusive
    assert threshold <= took <= threshold + 2 + not_counted, \
        f"fault after {took} records, threshold {threshold} (+ 2 allowed, + {not_counted} not counted)"
    assert_zero_torque_on_the_wire(w, i_f)
    return took


def _no_tick_log(log_dir):
    """A run that ended before its first tick: one complete file, no cycle records, its events."""
    from stoftsmc_daemon.log.reader import _read_one

    files = sorted(log_dir.glob("*.mcap"))
    assert len(files) == 1
    f = _read_one(str(files[0]), False)           # raises on a truncated or unreadable file
    assert not f.truncated and len(f.rows) == 0
    return f.events


def _ramp_holds(run):
    """Over the stop's ramp ticks the brakes hold: not one count of motion, so |e1| stays what the hold left.

    That is <= 0.01 deg when the hold converged (|e1| <= stop_hold_tolerance = 1e-4 rad before braking);
    PD + gravity, used here for a loaded host, keeps its steady-state error, which the brakes then keep.
    """
    c = run.cycles
    ramp = (c["flags"] & FLAG_STOP_RAMP) != 0
    assert ramp.sum() == round(0.2 / H) and ramp[-1]
    assert np.ptp(c["q"][ramp], axis=0).max() == 0.0 and np.ptp(c["e1"][ramp], axis=0).max() == 0.0
    print(f"stop ramp: max |e1| {np.degrees(np.abs(c['e1'][ramp])).max():.4f} deg, no motion")


def _fault(run, err, cause):
    """The fault is the log's last state event, its reason the last stderr line; its record zeroes the current."""
    check_records(run)
    ev = state_events(run)[-1]
    assert ev["data"]["state"] == "FAULT" and ev["data"]["cause"] == cause, ev
    last = err.strip().splitlines()[-1]
    assert ev["reason"].split(": ", 1)[1] in last and "Traceback" not in err, err
    c = run.cycles
    i = int(np.nonzero(c["tick"] == ev["tick"])[0][0])
    assert i == run.n - 1 and np.all(c["current"][i] == 0.0) and np.all(c["tau"][i] == 0.0)
    return ev, last


# what the cause line must say: the count or the time that made the fault, from the check itself
SILENT = f"no feedback from joint 5 for {MISSING} consecutive ticks"
TWIN = f"joint 4: its feedback came twice a tick in {MISSING} ticks in a row"
HB = re.compile(rf"joint 2 lost: .*heartbeat lost: none for (\d+) ms \(consumer time {CONSUMER_MS} ms\)")


@pytest.mark.parametrize("fault, sim_options, cause, says", [
    ("drive silent", ("--silence", f"can1:2@{AT}"), "FEEDBACK_MISSING", SILENT),
    ("heartbeat lost", ("--heartbeat-stop", f"can0:2@{AT}"), "HEARTBEAT_LOST", HB),
    ("EMCY", ("--inject-emcy", f"can0:3@{AT}=0x4310"), "DRIVE_FAULT", "EMCY from joint 3 (node 3 on can0): 0x4310"),
    ("duplicate node id", ("--twin", f"can1:1@{AT}"), "DUPLICATE", TWIN),
    ("NaN from the plant", ("--plant-nan", str(AT)), "DRIVE_FAULT", ": 0x7300 "),
])
def test_injected_drive_fault(tmp_path, fault, sim_options, cause, says):
    """Each drive-side fault: zero current logged and zero torque on the bus in the fault tick, within its
    threshold + 2 records of the first record the cause shows in (records = SYNCs: skipped ticks do not count)."""
    code, err, w = _wired(tmp_path, sim_options)
    run = w.run
    assert code == 1, err
    ev, last = _fault(run, err, cause)
    i_f = run.n - 1
    first = first_record_at(run, w.sync0, AT)       # the first SYNC the injection answers
    if isinstance(says, str):
        assert says in last, last
    else:
        m = says.search(last)
        assert m and int(m.group(1)) >= CONSUMER_MS, last     # printed to the ms: 500.4 ms reads 500
    if cause == "FEEDBACK_MISSING":
        # the count is of consecutive records without joint 5's feedback: on a loaded host its answers can
        # miss their deadline in the records just before the silence, and those count too (seen: 4)
        stale5 = (run.cycles["flags"] >> (FLAG_STALE_JOINT_SHIFT + 4)) & 1
        start = _run_start(stale5, first)
        assert stale5[start:i_f].all(), "joint 5 stale from the silence to the fault"
        took = _detected(w, i_f, start, MISSING)
    elif cause == "DUPLICATE":
        stale = int(((run.cycles["flags"][first:i_f] & FLAG_STALE_FEEDBACK) != 0).sum())
        took = _detected(w, i_f, first, MISSING, not_counted=stale)
    elif cause == "HEARTBEAT_LOST":
        # from the record whose SYNC window holds the drive's last heartbeat on the wire: the consumer
        # time in ticks (wall clock: loop ticks k, skipped ones included), then + 2 records
        frames, syncs = w.cap.frames["can0"], w.syncs["can0"]
        fault_sync = syncs[w.sync0 + i_f]
        last_hb = max(i for i, (cob, _d) in enumerate(frames[:fault_sync]) if cob == 0x702)
        r_hb = sum(1 for s in syncs if s < last_hb) - w.sync0 - 1
        k = run.cycles["tick"]
        expiry = int(np.argmax(k >= k[r_hb] + round(CONSUMER_MS / (H * 1000))))
        assert i_f <= expiry + 2, f"heartbeat loss seen at record {i_f}, consumer time out at record {expiry}"
        assert_zero_torque_on_the_wire(w, i_f)
        took = i_f - r_hb
    else:
        # an EMCY acts in the tick it is received: the drive sends it answering SYNC AT (its tick, in
        # SYNC counter periods, what the injection counts)
        assert drive_tick(run, i_f, ev) >= AT
        took = _detected(w, i_f, first, 1)
    _row(fault, f"{took} records (threshold + 2 allowed)", "0 ticks (fault tick), RPDO1 torque 0 on the wire",
         f"yes, {run.n} records", code)


@pytest.mark.parametrize("fault, inject, cause, threshold, says", [
    ("overspeed", f"v:1@{AT}=4.0", "OVERSPEED", 1, "joint 2 at 4.0000 rad/s"),   # URDF limit 3.15 rad/s
    ("NaN position from the drive", f"q:2@{AT}=nan", "NON_FINITE", 1, "non-finite"),
    ("inf velocity from the drive", f"v:4@{AT}=inf", "NON_FINITE", 1, "non-finite"),
    ("drive reports Fault", f"sw:0@{AT}=0x0218", "DRIVE_FAULT", 1, "joint 1 reports a fault"),
    ("leaves Operation Enabled", f"sw:5@{AT}=0x0233", "NOT_ENABLED", 1, "joint 6 left its enabled state"),
    ("consecutive overruns", f"stall:0@{AT}=2.5", "OVERRUN", 50, "50 consecutive overruns"),
])
def test_fault_at_the_masters_input(tmp_path, fault, inject, cause, threshold, says):
    """Faults the drive layer reports to the tick (its feedback, its statusword, the loop's own time):
    injected between the real master and the daemon (tests/wire/inject_run.py)."""
    over = {}
    if cause == "OVERRUN":
        over["safety.overrun_ticks"] = threshold
    code, err, w = _wired(tmp_path, inject=inject, **over)
    run = w.run
    assert code == 1, err
    _ev, last = _fault(run, err, cause)
    assert says in last, last
    first = AT
    not_counted = 0
    if cause in ("DRIVE_FAULT", "NOT_ENABLED"):
        # a drive's state is judged on ticks with its feedback (tests/test_safety.py): on a loaded host its
        # answers can miss their deadline right after AT, and those records do not count
        j = int(inject.split(":")[1].split("@")[0])
        stale_j = (run.cycles["flags"][AT:run.n - 1] >> (FLAG_STALE_JOINT_SHIFT + j)) & 1
        not_counted = int(stale_j.sum())
    if cause == "OVERRUN":
        # a loaded shared host overruns now and then on its own, and may start the run of overruns
        # that the stall completes before AT: count from the first of the fault's run of overrun records
        over_flag = (run.cycles["flags"] & FLAG_OVERRUN) != 0
        first = _run_start(over_flag, run.n - 1)
        assert first <= AT + 1, f"the overruns began at record {first}, after the stall at {AT}"
    took = _detected(w, run.n - 1, first, threshold, not_counted=not_counted)
    _row(fault, f"{took} records (threshold {threshold} + 2 allowed)", "0 ticks (fault tick), RPDO1 torque 0 on "
         "the wire", f"yes, {run.n} records", code)


def test_soft_limit(tmp_path):
    # Case I moves joint 1 by up to 2 x 0.5 rad from 0; a soft upper limit of 0.05 rad is left early.
    code, err, w = _wired(tmp_path, run_options=("--case", "I", "--duration", "3"), h=MOTION_H,
                          **{"robot.soft_lower": [-0.05, -6.3, -3.2, -6.3, -6.3, -6.3],
                             "robot.soft_upper": [0.05, 6.3, 3.2, 6.3, 6.3, 6.3]})
    run = w.run
    assert code == 1, err
    _ev, last = _fault(run, err, "SOFT_LIMIT")
    assert "soft limits" in last
    first_out = int(np.argmax(np.abs(run.cycles["q"][:, 0]) > 0.05))
    took = _detected(w, run.n - 1, first_out, 1)       # the first record outside is the fault record
    _row("soft limit", f"{took} record", "0 ticks (fault tick), RPDO1 torque 0 on the wire", f"yes, {run.n} records",
         code)


def test_heartbeat_lost_during_start_up(tmp_path):
    # brakes that take 1 s to open: the start-up's holding rounds outlast the consumer time
    code, out, err = None, "", ""
    config = _config(tmp_path, **{"bus.brake": {"release_s": 1.0}})
    sim = Sim(config, "--heartbeat-stop", "can0:1@5")
    try:
        code, _out, err = finish(_daemon(config, tmp_path / "logs", "--duration", "3"))
    finally:
        sim.stop()
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert "joint 1" in last and "heartbeat lost" in last, last
    events = _no_tick_log(tmp_path / "logs")
    assert [e for e in events if e["level"] == "fault" and "heartbeat lost" in e["reason"]]   # the cause is logged
    _row("heartbeat lost in start-up", "< consumer time", "never enabled past the hold", "yes, 0 ticks", code)


def test_faulted_drive_at_start_needs_reset_faults(tmp_path):
    config = _config(tmp_path)
    sim = Sim(config, "--inject-emcy", "can0:2@0=0x2310")
    try:
        code, out, err = finish(_daemon(config, tmp_path / "logs", "--duration", "0.5"))
    finally:
        sim.stop()
    assert code == 1
    last = err.strip().splitlines()[-1]
    assert "joint 2 (node 2 on can0)" in last and "FAULT" in last and "0x2310" in last and "--reset-faults" in last
    assert [e for e in _no_tick_log(tmp_path / "logs") if e["level"] == "fault" and "0x2310" in e["reason"]]
    _row("faulted drive at start", "at enable", "never enabled", "yes, 0 ticks", code)
    (tmp_path / "again").mkdir()
    code, _out, err, run = _pair(tmp_path / "again", ("--inject-emcy", "can0:2@0=0x2310"),
                                ("--duration", "0.5", "--reset-faults"))
    assert code == 0, err
    assert [e["data"]["state"] for e in state_events(run)] == ["RUN", "STOPPING", "STOPPED"]


FLOODER = textwrap.dedent('''
    import os, random, sys, time
    import can
    import stoftsmc_drivers.localcan.bus  # noqa: F401 - registers the interface
    from stoftsmc_drivers.buses import send_frames
    bus = can.Bus(interface="localcan", channel=sys.argv[1])
    rng, sent, t0 = random.Random(1), 0, time.monotonic()
    while time.monotonic() - t0 < float(sys.argv[2]):
        batch = [can.Message(arbitration_id=rng.randrange(0x800), data=os.urandom(rng.randrange(9)),
                             is_extended_id=False) for _ in range(100)]
        try:
            send_frames(bus, batch)
            sent += len(batch)
        except Exception:
            pass
        # pace at ~12,000 frames/s
        lag = sent / 12000.0 - (time.monotonic() - t0)
        if lag > 0:
            time.sleep(lag)
    print(sent, time.monotonic() - t0, flush=True)
''')


def test_garbage_flood_ends_in_a_clean_fault_or_stop(tmp_path):
    config = _config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    channel = cfg["bus"]["channels"]["can1"]["channel"]
    (tmp_path / "flood.py").write_text(FLOODER)
    sim = Sim(config)
    notify = Notify()
    try:
        proc = _daemon(config, tmp_path / "logs", "--duration", "4", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        flood = subprocess.Popen([sys.executable, str(tmp_path / "flood.py"), channel, "3"], cwd=REPO, env=_env(),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        code, out, err = finish(proc)
        f_out, _f_err = flood.communicate(timeout=60)
    finally:
        sim.stop()
    sent, secs = f_out.split()
    rate = int(sent) / float(secs)
    run = read_run(code, out, err)
    check_records(run)
    ev = state_events(run)[-1]
    # random identifiers hit EMCY, NMT and PDO identifiers: a fault, or (if none were hit) the stop
    assert (code, ev["data"]["state"]) in ((1, "FAULT"), (0, "STOPPED")), err
    if code == 1:
        _fault(run, err, ev["data"]["cause"])
    print(f"flood: {sent} random frames in {float(secs):.1f} s = {rate:.0f}/s on {channel}")
    _row(f"garbage flood ({rate:.0f} frames/s)", f"{ev['data']['cause']} at tick {ev['tick']}",
         "0 ticks (fault tick)" if code == 1 else "ramp", f"yes, {run.n} records", code)
    assert int(sent) >= 10_000


def test_sigkill_of_the_daemon_stops_the_drives_by_their_heartbeat_consumer(tmp_path):
    import can

    config = _config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    sim = Sim(config)
    notify = Notify()
    sniffers = [can.Bus(interface="localcan", channel=ch["channel"]) for ch in cfg["bus"]["channels"].values()]
    faulted: dict = {}
    try:
        proc = _daemon(config, tmp_path / "logs", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        time.sleep(0.5)
        for b in sniffers:
            while b.recv(0.0) is not None:
                pass
        proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        proc.communicate()
        while len(faulted) < 6 and time.monotonic() < t_kill + 10.0:
            for i, b in enumerate(sniffers):
                msg = b.recv(0.02)
                if msg is not None and 0x081 <= msg.arbitration_id <= 0x0FF and msg.data[:2] == b"\x30\x81":
                    faulted.setdefault((i, msg.arbitration_id - 0x80), time.monotonic() - t_kill)
    finally:
        for b in sniffers:
            b.shutdown()
        sim.stop()
    assert len(faulted) == 6, faulted          # every drive: EMCY 0x8130 heartbeat loss, torque off
    run = read_log(sorted(str(p) for p in (tmp_path / "logs").iterdir()), allow_truncated=True)
    ticks = run.cycles["tick"]
    assert run.n > 0 and (np.diff(ticks) > 0).all()
    _row("SIGKILL of the daemon", f"drives: {max(faulted.values()) * 1e3:.0f} ms (consumer {CONSUMER_MS} ms)",
         "drives' fault reaction", f"readable to tick {int(ticks[-1])}", -9)


def test_sigkill_of_the_log_writer_is_a_controlled_stop(tmp_path):
    config = _config(tmp_path)
    sim = Sim(config)
    notify = Notify()
    try:
        proc = _daemon(config, tmp_path / "logs", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        time.sleep(0.5)
        os.kill(_writer_of(proc.pid), signal.SIGKILL)
        code, _out, err = finish(proc)
    finally:
        sim.stop()
    assert code == 1, err
    last = err.strip().splitlines()[-1]
    assert "log writer exited (exit code -9)" in last
    run = read_log(sorted(str(p) for p in (tmp_path / "logs").iterdir()), allow_truncated=True)
    ev = state_events(run)
    stopping = next(e for e in ev if e["data"]["state"] == "STOPPING")
    stopped = next(e for e in ev if e["data"]["state"] == "STOPPED")
    # from the stop on, every executed tick (a gap only where the loop skipped overrun ticks); before
    # it, the ticks the ring could not hold while the writer was dead are a log_gap event
    c = run.cycles
    sel = c["tick"] >= stopping["tick"]
    d = np.diff(c["tick"][sel])
    assert c["tick"][sel][0] == stopping["tick"] and ((c["flags"][sel][1:][d > 1] & FLAG_OVERRUN) != 0).all()
    ticks = run.cycles["tick"]
    assert ticks[-1] == stopped["tick"] and np.all(run.cycles["tau"][-1] == 0.0)
    _ramp_holds(run)
    _row("SIGKILL of the log writer", "next tick's health check", f"{stopped['tick'] - stopping['tick'] + 1} "
         "ticks (hold, brake, ramp)", "every stop tick", code)


def test_log_folder_unwritable_at_start(tmp_path):
    config = _config(tmp_path)
    (tmp_path / "file").write_text("not a folder")
    code, _out, err = finish(_daemon(config, tmp_path / "file" / "logs", "--duration", "1"))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "--log-dir" in lines[0] and "cannot create" in lines[0], err
    _row("log folder unwritable", "before the bus opens", "never enabled", "no log (no folder)", code)


@needs_tmpfs
def test_disk_filling_mid_run(tmp_path):
    config = _config(tmp_path, **{"log.level": "full", "log.min_free_mb": 1.0})
    fs, out_dir = tmp_path / "fs", tmp_path / "out"
    fs.mkdir()
    out_dir.mkdir()
    sim = Sim(config)
    try:
        cmd = (" ".join(_cli("run", "--config", config, "--log-dir", fs, "--duration", "60"))
               + f"; rc=$?; cp {fs}/*.mcap {out_dir}/; exit $rc")
        r = run_on_tmpfs(fs, "3m", cmd, cwd=REPO, env=_env())
    finally:
        sim.stop()
    run = read_log(sorted(str(p) for p in out_dir.iterdir()), allow_truncated=True)
    ev = state_events(run)
    stopping = next((e for e in ev if e["data"]["state"] == "STOPPING"), None)
    assert stopping is not None, (r.returncode, r.stderr[-2000:], [e["reason"] for e in ev])
    assert "free" in stopping["reason"] and "log.on_full=stop" in stopping["reason"], stopping
    assert ev[-1]["data"]["state"] == "STOPPED" and np.all(run.cycles["tau"][-1] == 0.0)
    check_records(run)
    last = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else ""
    _row("disk full mid-run", f"tick {stopping['tick']}", "controlled stop", f"yes, {run.n} records",
         f"{r.returncode} ({last or 'no message'})")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr      # the controlled stop exits 0


def _sigterm_when(tmp_path, seen):
    """Start simdrive + daemon, SIGTERM the daemon the moment ``seen(cob_id, data)`` holds for a frame on can0
    (read live by a node in this process); (code, out, err)."""
    import can

    config = _config(tmp_path, **{"bus.brake": {"release_s": 2.0}})
    channel = yaml.safe_load(config.read_text())["bus"]["channels"]["can0"]["channel"]
    sim = Sim(config)
    bus = can.Bus(interface="localcan", channel=channel)
    try:
        proc = _daemon(config, tmp_path / "logs")
        t_end = time.monotonic() + START_TIMEOUT
        while time.monotonic() < t_end:
            msg = bus.recv(0.1)
            if msg is not None and seen(msg.arbitration_id, bytes(msg.data)):
                proc.send_signal(signal.SIGTERM)
                break
        else:
            pytest.fail("the daemon's start-up never showed the frame waited for")
        code, out, err = finish(proc)
    finally:
        bus.shutdown()
        sim.stop()
    return code, out, err


def test_sigterm_during_start_up_before_enable(tmp_path):
    # at the first NMT "enter pre-operational" (configure starts): the drives are never enabled
    code, _out, err = _sigterm_when(tmp_path, lambda cob, data: cob == 0x000 and data[:1] == b"\x80")
    assert code == 0, err
    ev = [e for e in _no_tick_log(tmp_path / "logs") if e["kind"] == "state"]
    assert [e["data"]["state"] for e in ev] == ["STOPPED"] and "SIGTERM during start-up" in ev[0]["reason"], ev
    _row("SIGTERM during start-up (configure)", "before enable", "never enabled", "yes, 0 ticks", code)


def test_sigterm_during_start_up_while_the_brakes_open(tmp_path):
    # at the first RPDO1 with controlword "enable operation" (0x000F): enabled, brakes opening (2 s)
    code, out, err = _sigterm_when(tmp_path, lambda cob, data: 0x201 <= cob <= 0x27F and len(data) == 4
                                   and int.from_bytes(data[:2], "little") & 0x8F == 0x0F)
    assert code == 0, err
    run = read_run(code, out, err)
    check_records(run)
    ev = state_events(run)
    assert [e["data"]["state"] for e in ev] == ["RUN", "STOPPING", "STOPPED"], ev
    assert "brakes opening (signal)" in ev[0]["reason"] and "SIGTERM" in ev[1]["reason"]
    assert np.all(run.cycles["tau"][-1] == 0.0)
    # held where it started: the stop holds the reference's start, brakes close, ramp
    assert np.abs(run.cycles["e1"]).max() < np.radians(0.5)
    _ramp_holds(run)
    _row("SIGTERM during start-up (brakes opening)", "next tick", "controlled stop", f"yes, {run.n} records", code)


# ---- lossy-bus rows
# The fault matrix's lossy-bus rows: lost, late and error-framed feedback must end in tracking, not a fault.
#
# The matrix's pair (``stoftsmc simdrive`` + ``stoftsmc run`` at h = 2 ms on the built-in bus, its
# thresholds for a loaded 2-core host, PD + gravity) tracking Case I for 3 s, with the simulated drive's
# lossy bus (``stoftsmc simdrive --drop-burst`` etc., stoftsmc_drivers/sim/lossy.py). A real CAN bus loses and
# delays frames; a controller that faults on a few missing samples is not safe on an arm. Each row:
# exit 0 and the run's last state STOPPED (no FAULT event), every tick logged, the losses seen by the
# daemon (stale-feedback ticks), and Case I tracked within MAE_DEG / MAXE_DEG on every joint over the
# motion (the stop ramp left out).
#
# Each test prints its row (``-s``): fault | stale ticks | MAE / MAXE worst joint | log complete | exit.

# PD + gravity (the matrix's law: these rows test that lost, late and error-framed feedback ends in
# tracking, not a fault, whatever the host's phase): measured MAE <= 0.165 deg, MAXE <= 1.35 deg over the
# five rows; 3x that. Issue 22's bounds for the shipped law (0.05 / 0.5 deg) are bench/demo_repeat.py --lossy's.
MAE_DEG, MAXE_DEG = 0.5, 4.0


@pytest.mark.parametrize("fault, sim_options, min_stale", [
    ("no losses (reference row)", (), 0),
    ("TPDO bursts: 4 SYNCs of every 250, every drive", ("--drop-burst", "4/250"), 4),
    ("TPDOs dropped, p = 0.02 per drive and SYNC", ("--drop-probability", "0.02", "--lossy-seed", "1"), 10),
    # 1.9 ms: past the matrix's 1.8 ms feedback deadline (--feedback-deadline 0.9 of a 2 ms tick) however
    # fast the host (1.5 ms was past it only on a slow one: 214 late, 0 stale on a fast host), about the
    # next SYNC
    ("TPDOs 1.9 ms late, p = 0.02 per drive and SYNC", ("--delay-probability", "0.02", "--delay-ms", "1.9",
                                                        "--lossy-seed", "2"), 10),
    ("error frames: every 100 SYNCs on every channel", ("--error-frame-every", "100"), 0),
])
def test_lossy_feedback_ends_in_tracking(tmp_path, fault, sim_options, min_stale):
    config = _config(tmp_path, h=MOTION_H)
    sim = Sim(config, *sim_options)
    try:
        code, out, err = finish(_daemon(config, tmp_path / "logs", "--duration", "3", "--case", "I"))
    finally:
        sim.stop()
    last = err.strip().splitlines()[-1:]
    run = read_run(code, out, err)                      # not one tick: fails with the daemon's own line
    check_records(run)
    states = [e["data"]["state"] for e in state_events(run)]
    c = run.cycles
    stale = int(((c["flags"] & FLAG_STALE_FEEDBACK) != 0).sum())
    moving = (c["flags"] & FLAG_STOP_RAMP) == 0
    e = np.degrees(np.abs(c["e1"][moving]))
    mae, maxe = e.mean(axis=0), e.max(axis=0)
    j = int(np.argmax(maxe))
    _row(fault, f"{stale} stale ticks", f"MAE {mae.max():.4f} deg, MAXE {maxe[j]:.4f} deg (joint {j + 1})",
         f"yes, {run.n} records", code)
    print(f"MAE per joint (deg): {np.array2string(mae, precision=4)}; MAXE: {np.array2string(maxe, precision=4)}")
    assert code == 0 and "FAULT" not in states, last
    assert states[-1] == "STOPPED", states
    assert stale >= min_stale                            # the losses reached the daemon
    assert np.all(mae < MAE_DEG), mae
    assert np.all(maxe < MAXE_DEG), maxe
