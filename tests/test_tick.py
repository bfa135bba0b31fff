"""The control tick as a unit, in-process against a fake master: fault in the same tick, stop ramp, flags.

:class:`ControlTick` runs with the real law (ur5.yaml's controller) and reference
(Case I) and a fake master (tests/fake_master.py); a fake ticker supplies the timing,
so nothing here sleeps or depends on the machine's speed. The last tests run the
whole :class:`Daemon` in-process through its ``master_factory``.
"""

from __future__ import annotations

import math
import tracemalloc

import can
import numpy as np
import pytest

from stoftsmc_base.errors import RuntimeFault
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.daemon import Daemon
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_FAULT, FLAG_OVERRUN, FLAG_STALE_FEEDBACK, FLAG_STOP_RAMP
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.safety import Cause, State
from stoftsmc_daemon.startup import CHECK_ROUNDS_BEFORE_ENABLE, SETTLE_ROUNDS
from stoftsmc_drivers.master_base import EventKind
from tests.fake_master import FakeMaster
from tests.helpers.tick_rig import CFG, Q0, H, Rig


@pytest.fixture(scope="module")
def model():
    return RobotModel(CFG.robot.urdf)


def test_nominal_ticks_write_the_laws_torque_and_record_it(model):
    rig = Rig(model)
    for k in range(10):
        assert rig.run(k) == State.RUN
    log = rig.log
    assert log["tick"].tolist() == list(range(10)) and np.allclose(log["t"], np.arange(10) * H)
    assert (log["flags"] & (FLAG_FAULT | FLAG_STALE_FEEDBACK | FLAG_OVERRUN | FLAG_STOP_RAMP) == 0).all()
    assert np.array_equal(rig.master.written[-1], log["tau"][-1]) and np.array_equal(log["current"][-1], log["tau"][-1])
    q_ref = np.empty(6)
    rig.ref.sample(9 * H, q_ref, np.empty(6), np.empty(6))
    assert np.array_equal(log["q_ref"][-1], q_ref) and np.allclose(log["e1"][-1], q_ref - Q0)


def test_drive_fault_event_zeroes_the_current_in_the_same_tick(model):
    rig = Rig(model, {5: [("event", 2, EventKind.FAULT, 0x2310)]})
    ks = rig.until_final()
    log = rig.log
    assert ks[-1] == 5 and rig.safety.state == State.FAULT and rig.safety.cause == Cause.DRIVE_FAULT
    assert rig.safety.reason == "fake event 0x2310 from joint 2"
    assert rig.master.quick_stops == [5] and len(rig.master.written) == 5      # no torque written in tick 5
    last = log[-1]
    assert last["tick"] == 5 and last["flags"] & FLAG_FAULT
    assert np.all(last["tau"] == 0.0) and np.all(last["current"] == 0.0)
    assert not (log["flags"][:-1] & FLAG_FAULT).any()
    # the law did not run in the fault tick: e1 is fresh, no law output
    assert np.allclose(last["e1"], last["q_ref"] - Q0) and np.all(last["tau_cmd"] == 0.0)


def test_warning_reset_and_heartbeat_events_do_not_fault(model):
    rig = Rig(model, {2: [("event", 0, EventKind.WARNING, 0x4210), ("event", 0, EventKind.RESET, 0),
                          ("event", 1, EventKind.HEARTBEAT, 0x05)]})
    assert [rig.run(k) for k in range(5)] == [State.RUN] * 5


def test_drive_leaving_its_enabled_state_faults_in_that_tick(model):
    rig = Rig(model, {7: [("disable", 4)]})
    assert rig.until_final()[-1] == 7
    assert rig.safety.cause == Cause.NOT_ENABLED and rig.safety.reason == "joint 5 left its enabled state: fake drive 4 state"
    assert np.all(rig.log[-1]["current"] == 0.0)


@pytest.mark.parametrize("action, cause", [
    (("v", 1, 4.0), Cause.OVERSPEED),            # UR5 joint 2's URDF limit: 3.15 rad/s
    (("v", 4, -math.inf), Cause.NON_FINITE),
    (("q", 2, math.nan), Cause.NON_FINITE),
])
def test_overspeed_and_non_finite_feedback_zero_the_current_in_that_tick(model, action, cause):
    """The master's input (what collect() hands the tick) at tick 6: the fault record is tick 6's, its tau and
    current are 0, the drives got the zero-and-quick-stop in that tick and no torque was written."""
    rig = Rig(model, {6: [action]})
    assert rig.until_final()[-1] == 6
    assert rig.safety.cause == cause and rig.safety.since_tick == 6
    assert rig.master.quick_stops == [6] and len(rig.master.written) == 6
    last = rig.log[-1]
    assert last["tick"] == 6 and last["flags"] & FLAG_FAULT
    assert np.all(last["tau"] == 0.0) and np.all(last["current"] == 0.0) and np.all(rig.master.current == 0.0)


def test_missing_feedback_flags_stale_then_faults_after_n_ticks(model):
    rig = Rig(model, {k: [("missing", 3)] for k in range(4, 20)}, missing_ticks=3)
    rig.until_final()
    log = rig.log
    stale = (log["flags"] & FLAG_STALE_FEEDBACK) != 0
    assert log["tick"][stale].tolist() == [4, 5, 6]                  # the third missing tick is the fault
    assert log["tick"][-1] == 6 and log["flags"][-1] & FLAG_FAULT
    assert rig.safety.cause == Cause.FEEDBACK_MISSING and "joint 4" in rig.safety.reason


def _memoryless(rig, model):
    """The rig's law replaced by PD + gravity: it runs on the tick's dead reckoning as it is."""
    rig.ctrl = rig.tick.ctrl = Controller.from_config(CFG, model, law="pd-gravity")
    rig.ctrl.reset(Q0)


def test_a_stale_joint_is_dead_reckoned_from_its_last_sample_and_that_is_what_the_law_and_log_see(model):
    # joint 3 reports 0.5 rad/s at Q0[3]; its feedback misses ticks 4 and 7 (5 and 6 skipped by an overrun)
    script = {0: [("v", 3, 0.5)], 4: [("missing", 3)], 5: [("missing", 3)], 6: [("q", 3, Q0[3] + 0.004)]}
    rig = Rig(model, script, missing_ticks=3)
    _memoryless(rig, model)
    for k in (0, 1, 2, 3, 4, 7, 8):
        assert rig.run(k) == State.RUN
    log = rig.log
    q3 = log["q"][:, 3]
    assert log["tick"].tolist() == [0, 1, 2, 3, 4, 7, 8]
    assert q3[4] == pytest.approx(Q0[3] + 0.5 * 1 * H)         # one period on from tick 3's sample
    assert q3[5] == pytest.approx(Q0[3] + 0.5 * 4 * H)         # tick 7: four periods on (skipped ones count)
    assert q3[6] == Q0[3] + 0.004                               # fresh again: the measurement itself
    assert np.array_equal(log["q"][:, :3], np.tile(Q0[:3], (7, 1)))   # the joints with feedback: as measured
    stale = (log["flags"] & FLAG_STALE_FEEDBACK) != 0
    assert stale.tolist() == [False] * 4 + [True, True, False]
    assert np.allclose(log["e1"][5], log["q_ref"][5] - log["q"][5])  # the law ran on the estimate


def test_a_late_answer_is_the_sample_of_its_own_tick_and_dead_reckoning_moves_on_from_it(model):
    # joint 3 at 0.5 rad/s misses tick 4; its answer to tick 4 (q0 + 3 mrad, 0.2 rad/s) comes after tick 4's
    # deadline, so tick 5 is stale too but starts from that sample; tick 7 (6 skipped) is missing as well
    q_late = Q0[3] + 0.003
    script = {0: [("v", 3, 0.5)], 4: [("missing", 3)], 5: [("late", 3, q_late, 0.2)], 6: [("missing", 3)]}
    rig = Rig(model, script, missing_ticks=10)
    _memoryless(rig, model)
    for k in (0, 1, 2, 3, 4, 5, 7):
        assert rig.run(k) == State.RUN
    q3 = rig.log["q"][:, 3]
    assert q3[4] == pytest.approx(Q0[3] + 0.5 * H)             # tick 3's sample, one period on
    assert q3[5] == pytest.approx(q_late + 0.2 * H)            # tick 4's late sample, one period on
    assert q3[6] == pytest.approx(q_late + 0.2 * 3 * H)        # tick 7: three periods on from tick 4
    assert ((rig.log["flags"][4:] & FLAG_STALE_FEEDBACK) != 0).all()   # late is not fresh: still stale


def test_dead_reckoning_moves_a_stale_joint_for_at_most_extrapolate_s_then_holds(model):
    script = {0: [("v", 3, 0.5)], **{k: [("missing", 3)] for k in range(4, 9)}}
    rig = Rig(model, script, missing_ticks=10)
    _memoryless(rig, model)
    rig.tick.extrapolate_s = 2 * H
    for k in range(9):
        assert rig.run(k) == State.RUN
    q3 = rig.log["q"][:, 3]
    # ticks 4..8 stale: 1, 2 periods on, then held at 2 periods (the horizon), not 3, 4, 5
    np.testing.assert_allclose(q3[4:], Q0[3] + 0.5 * H * np.array([1, 2, 2, 2, 2]), rtol=0, atol=1e-15)


def test_an_sto_law_runs_a_stale_joint_on_its_open_loop_prediction_and_that_is_what_the_log_sees(model):
    # the demo's STO law: joint 3's feedback misses ticks 4-6 (6 after an overrun skipped 5)
    script = {0: [("v", 3, 0.5)], 4: [("missing", 3)], 5: [("missing", 3)]}
    rig = Rig(model, script, missing_ticks=5)
    for k in (0, 1, 2, 3, 4, 6):
        assert rig.run(k) == State.RUN
    log = rig.log
    q3, v3 = log["q"][:, 3], log["v"][:, 3]
    assert q3[3] == Q0[3] and v3[3] == 0.5                      # fresh: as measured
    # stale: eq. 5 from the law's last position and velocity, x2 = the observer's z2
    assert q3[4] == Q0[3] + H * 0.5 and v3[4] == log["z2"][4, 3]
    assert q3[5] == q3[4] + 2 * H * v3[4]                       # tick 6: two periods on (5 skipped)
    assert np.allclose(log["e1"][4:, 3], log["q_ref"][4:, 3] - q3[4:])   # the law ran on what is logged


def test_collect_error_is_a_feedback_fault_with_zero_current(model):
    rig = Rig(model, {3: [("raise", "bus can0: recv failed")]})
    assert rig.until_final()[-1] == 3
    assert rig.safety.cause == Cause.FEEDBACK_MISSING and rig.safety.reason == "bus: bus can0: recv failed"
    assert rig.master.quick_stops == [3] and np.all(rig.log[-1]["tau"] == 0.0)


def test_overrun_flag_follows_the_ticker(model):
    rig = Rig(model)
    rig.run(0)
    rig.timing.last_overrun = True
    rig.timing.late_ns = 123
    rig.run(3)                       # ticks 1 and 2 skipped
    log = rig.log
    assert log["tick"].tolist() == [0, 3]
    assert not log["flags"][0] & FLAG_OVERRUN and log["flags"][1] & FLAG_OVERRUN
    assert log["wake_late_ns"][1] == 123


def test_stop_ramp_scales_the_hold_torque_to_zero_then_stops(model):
    rig = Rig(model, ramp_ticks=4)
    for k in range(3):
        rig.run(k)
    rig.safety.request_stop("test stop", 3)
    q_ref_held = rig.log["q_ref"][-1].copy()
    states, law = [], []
    for k in range(3, 10):
        states.append(rig.run(k))
        law.append(rig.ctrl.out.tau.copy())      # the law's own (saturated) torque of this tick
        if states[-1] == State.STOPPED:
            break
    assert states == [State.STOPPING] * 3 + [State.STOPPED]
    log = rig.log[3:]
    assert (log["flags"] & FLAG_STOP_RAMP != 0).all()
    # hold the last reference position, at rest
    assert np.all(log["q_ref"] == q_ref_held) and np.all(log["v_ref"] == 0.0) and np.all(log["a_ref"] == 0.0)
    written = rig.master.written[3:]
    for i, scale in enumerate([0.75, 0.5, 0.25, 0.0]):
        assert np.array_equal(written[i], scale * law[i]), i       # scaled law torque is written ...
        assert np.array_equal(log["tau"][i], written[i])           # ... and logged
    assert np.abs(law[0]).max() > 0.0 and np.all(written[-1] == 0.0)


class LoopBackBus:
    """A python-can bus stand-in for the real CiA 402 master: each SYNC queues this bus's TPDO1s.

    The TPDO1 frames are preallocated and repacked in place (``set_q``), so the transport
    itself allocates nothing; what the master does with them is what is measured.
    """

    def __init__(self, drives):
        from stoftsmc_drivers.cia402 import frames as c
        from stoftsmc_drivers.units import JointScaling

        self._c = c
        self.drives = [(j, JointScaling.from_drive(d)) for j, d in drives]
        self.tpdo = [can.Message(arbitration_id=c.TPDO1_BASE + d.node_id, data=bytearray(8), is_extended_id=False)
                     for _, d in drives]
        self._queue: list = []
        self._i = 0
        self.syncs = 0
        self.counters = [0] * 300           # the first SYNC counters (preallocated: not the tick's)

    def set_q(self, q) -> None:
        for (j, s), m in zip(self.drives, self.tpdo):
            self._c.TPDO1.pack_into(m.data, 0, s.rad_to_counts(float(q[j])), 0)

    def send(self, msg, timeout=None):
        if msg.arbitration_id == self._c.SYNC_ID:
            if self.syncs < 300:
                self.counters[self.syncs] = msg.data[0]
            self.syncs += 1
            self._queue, self._i = self.tpdo, 0

    def send_batch(self, msgs):
        pass

    def recv(self, timeout=None):
        if self._i < len(self._queue):
            self._i += 1
            return self._queue[self._i - 1]
        return None

    def fileno(self):
        raise NotImplementedError

    def shutdown(self):
        pass


def _real_master(monkeypatch):
    import stoftsmc_drivers.master_base as base
    from stoftsmc_drivers.cia402.drive_master import Cia402Master

    buses = {ch.name: LoopBackBus([(j, d) for j, d in enumerate(CFG.bus.drives) if d.channel == ch.name])
             for ch in CFG.bus.channels}
    monkeypatch.setattr(base, "open_buses", lambda cfg: dict(buses))
    m = Cia402Master(CFG.bus, H)
    m.open()
    m.statusword[:] = 0x0237          # Operation Enabled, as the drives' TPDO2 said at enable()
    m._cw[:] = [0x0F] * m.n
    for b in buses.values():
        b.set_q(Q0)
    return m, buses


@pytest.mark.parametrize("master", ["fake", "cia402"])
def test_no_allocation_left_over_from_10000_ticks(model, monkeypatch, master):
    """Blocks allocated during 10,000 ticks and still alive after them: a fixed handful, not per tick.

    The real law (STO-FTSMC), the real reference (Case I: the sinusoid kernel), the record
    fill, and with ``cia402`` the real CiA 402 master's SYNC / decode / encode path on a
    loop-back transport (the measured position follows the reference, one tick late).
    Transient allocations freed within the tick are not counted here; what remains of them
    (pinocchio's returned arrays, python-can's Message per received frame on a real bus,
    numpy scalars of the safety checks) is bounded by the peak test below.
    """
    rig = Rig(model, keep=False)
    rig.master.keep_writes = False
    buses = {}
    if master == "cia402":
        rig.master, buses = _real_master(monkeypatch)
        rig.tick.master = rig.master

    def run(k):
        st = rig.run(k)
        for b in buses.values():
            b.set_q(rig.tick.q_ref)
        return st

    for k in range(200):                           # warm-up: first-call caches, numba dispatch
        run(k)
    tracemalloc.start(10)
    try:
        before = tracemalloc.take_snapshot()
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for k in range(200, 10_200):
            assert run(k) == State.RUN
        after = tracemalloc.take_snapshot()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    grown = [s for s in after.compare_to(before, "traceback") if s.count_diff > 0]
    blocks = sum(s.count_diff for s in grown)
    where = "\n".join(f"{s.count_diff} blocks {s.size_diff} B at {s.traceback.format()[-1].strip()}" for s in grown[:5])
    print(f"blocks left over after 10,000 ticks: {blocks}; transient peak {peak - base} B\n{where}")
    assert blocks < 20, where
    # the most any one tick held at once beyond the start (the snapshot above included): a few kB
    assert peak - base < 64_000
    if buses:
        b = next(iter(buses.values()))
        assert b.syncs == 10_200 and b.counters[:3] == [1, 2, 3] and b.counters[240:242] == [1, 2]


# ---------------------------------------------------------------------- the daemon in-process

def _daemon(tmp_path, script=None, duration=0.3, **kw):
    made = []

    def factory(bus_cfg, h):
        m = FakeMaster(bus_cfg, h, q0=Q0, script=script)
        made.append(m)
        return m

    d = Daemon(CFG, duration=duration, log_dir=tmp_path, rt_priority=0, lock_memory=False,
               master_factory=factory, **kw)
    return d, made


def test_daemon_runs_the_tick_until_the_duration_then_stops_in_order(tmp_path):
    d, made = _daemon(tmp_path)
    rep = d.run()
    assert rep.state == "STOPPED" and rep.exit_code == 0
    m = made[0]
    assert m.calls == ["open", "configure", "enable", "cyclic True", "engage_brakes", "cyclic False", "disable", "close"]
    run = read_log(rep.files)
    states = [e["data"]["state"] for e in run.events if e["kind"] == "state"]
    assert states == ["RUN", "STOPPING", "STOPPED"]
    c = run.cycles
    assert run.n == rep.ticks and c["tick"][-1] == rep.last_tick and np.all(c["tau"][-1] == 0.0)
    # hold, brake (law torque, not flagged), then the ramp's flagged ticks to the end
    ramp = c["flags"] & FLAG_STOP_RAMP != 0
    n_ramp = int(round(CFG.safety.stop_ramp_s / CFG.h))
    assert ramp[-n_ramp:].all() and not ramp[:-n_ramp].any()


def test_daemon_fault_ends_with_the_fault_record_and_a_closed_log(tmp_path):
    # the script counts syncs: settle rounds and the exchange check's before enable, and after it for
    # the brakes' release, so loop tick k answers sync k + before
    assert CFG.safety.start_exchange_check
    before = 2 * SETTLE_ROUNDS + CHECK_ROUNDS_BEFORE_ENABLE + max(CFG.bus.brake.ticks(CFG.h)[1])
    d, made = _daemon(tmp_path, {before + 10: [("event", 1, EventKind.FAULT, 0x4310)]}, duration=2.0)
    with pytest.raises(RuntimeFault, match="fake event 0x4310 from joint 1"):
        d.run()
    m = made[0]
    assert m.quick_stops[0] == before + 10 and m.calls[-2:] == ["disable", "close"]
    run = read_log(d.report.files)
    c = run.cycles
    assert c["flags"][-1] & FLAG_FAULT and np.all(c["current"][-1] == 0.0)
    last = [e for e in run.events if e["kind"] == "state"][-1]
    # the 11th loop SYNC: tick 10, or later when a loaded host made the loop skip ticks (flagged)
    assert last["data"]["state"] == "FAULT" and last["data"]["cause"] == "DRIVE_FAULT"
    assert run.n == 11 and last["tick"] == c["tick"][-1] >= 10
