"""The safety state machine, one transition per test, driven with hand-made per-tick inputs.

The inputs are the drive layer's protocol-neutral :class:`Feedback` (no protocol bits here)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stoftsmc_daemon.safety import Cause, Safety, State
from stoftsmc_drivers.master_base import EventKind, Feedback

N = 6


def machine(**kw):
    args = dict(missing_ticks=3, overrun_ticks=5, ramp_ticks=4)
    args.update(kw)
    return Safety(-np.ones(N), np.ones(N), 2 * np.ones(N), **args)


def inputs():
    fb = Feedback.empty(N, describe_event=lambda e: f"EMCY 0x{e.code:04X} from drive {e.joint}",
                        describe_state=lambda j: f"Quick Stop Active (statusword 0x0217) on drive {j}")
    fb.missing[:] = False
    fb.enabled[:] = True
    fb.overruns = 0
    return fb


def check(s, k, x):
    return s.check_input(k, x, x.overruns)


def test_nominal_stays_running():
    s, x = machine(), inputs()
    for k in range(100):
        assert check(s, k, x) == State.RUN
        assert s.check_output(k, np.ones(N)) == State.RUN
        assert s.ramp(k) == 1.0
    assert not s.changed and s.cause == Cause.NONE


def test_missing_feedback_counts_consecutive_ticks_only():
    s, x = machine(), inputs()
    x.missing[2] = True
    assert check(s, 0, x) == State.RUN
    assert check(s, 1, x) == State.RUN
    x.missing[2] = False                      # one good tick resets the count
    assert check(s, 2, x) == State.RUN
    x.missing[2] = True
    for k in (3, 4):
        assert check(s, k, x) == State.RUN
    assert check(s, 5, x) == State.FAULT
    assert s.changed and s.since_tick == 5 and s.cause == Cause.FEEDBACK_MISSING
    assert "joint 3" in s.reason and "3 consecutive" in s.reason


def test_emcy_faults_but_error_reset_does_not():
    s, x = machine(), inputs()
    x.events.add(2, EventKind.RESET, 0x0000)
    x.events.add(2, EventKind.HEARTBEAT, 0x05)
    x.events.add(2, EventKind.WARNING, 0x4210)
    assert check(s, 0, x) == State.RUN
    x.events.add(3, EventKind.FAULT, 0x2310)
    assert check(s, 1, x) == State.FAULT
    assert s.cause == Cause.DRIVE_FAULT and s.reason == "EMCY 0x2310 from drive 3"


def test_fault_state_faults_unless_drive_missing():
    s, x = machine(), inputs()
    x.fault[1] = True
    x.enabled[1] = False
    x.missing[1] = True                       # a stale state report is not judged
    assert check(s, 0, x) == State.RUN
    x.missing[1] = False
    assert check(s, 1, x) == State.FAULT
    assert s.cause == Cause.DRIVE_FAULT and s.reason.startswith("joint 2 reports a fault: ")


def test_events_beyond_capacity_are_counted_not_lost_silently():
    x = inputs()
    for _ in range(len(x.events.slots) + 2):
        x.events.add(0, EventKind.WARNING, 1)
    assert len(x.events) == len(x.events.slots) and x.counters.events_lost == 2
    with pytest.raises(IndexError):
        x.events[len(x.events)]


def test_leaving_the_enabled_state_faults_unless_drive_missing():
    s, x = machine(), inputs()
    x.enabled[4] = False                      # e.g. CiA 402 Quick Stop Active
    x.missing[4] = True                       # stale state report: not judged
    assert check(s, 0, x) == State.RUN
    x.missing[4] = False
    assert check(s, 1, x) == State.FAULT
    assert s.cause == Cause.NOT_ENABLED
    assert s.reason == "joint 5 left its enabled state: Quick Stop Active (statusword 0x0217) on drive 4"


@pytest.mark.parametrize("field,value,cause", [
    ("q", 1.5, Cause.SOFT_LIMIT), ("q", -1.01, Cause.SOFT_LIMIT), ("v", -2.5, Cause.OVERSPEED),
    ("q", math.nan, Cause.NON_FINITE), ("v", math.inf, Cause.NON_FINITE),
])
def test_limits_and_non_finite_feedback(field, value, cause):
    s, x = machine(), inputs()
    getattr(x, field)[1] = value
    assert check(s, 7, x) == State.FAULT
    assert s.cause == cause and s.since_tick == 7
    if cause != Cause.NON_FINITE:
        assert "joint 2" in s.reason


def test_consecutive_overruns():
    s, x = machine(), inputs()
    x.overruns = 4
    assert check(s, 0, x) == State.RUN
    x.overruns = 5
    assert check(s, 1, x) == State.FAULT and s.cause == Cause.OVERRUN


def test_non_finite_torque():
    s = machine()
    tau = np.zeros(N)
    tau[3] = math.nan
    assert s.check_output(0, tau) == State.FAULT and s.cause == Cause.NON_FINITE


def test_controlled_stop_ramps_to_zero_then_stopped():
    s, x = machine(ramp_ticks=4), inputs()
    assert s.request_stop("SIGTERM", 10) == State.STOPPING and s.changed
    scales = []
    for k in range(11, 20):
        check(s, k, x)
        scales.append(s.ramp(k))
        if s.state == State.STOPPED:
            break
    assert scales == [0.75, 0.5, 0.25, 0.0]
    assert s.state == State.STOPPED and s.since_tick == 14
    assert s.request_stop("again", 20) == State.STOPPED        # final
    assert s.fault(Cause.DRIVE_FAULT, "late", 21) == State.STOPPED


def test_fault_during_stop_wins_and_is_final():
    s, x = machine(ramp_ticks=100), inputs()
    s.request_stop("SIGINT", 0)
    x.q[0] = 5.0
    assert check(s, 1, x) == State.FAULT and s.cause == Cause.SOFT_LIMIT
    x.q[0] = 0.0
    assert check(s, 2, x) == State.FAULT and not s.changed
    assert s.ramp(2) == 0.0


def test_zero_ramp_stops_at_once():
    s = machine(ramp_ticks=0)
    assert s.request_stop("SIGTERM", 3) == State.STOPPED


def test_bad_arguments():
    with pytest.raises(ValueError):
        Safety(np.zeros(6), np.ones(5), np.ones(6), missing_ticks=1, overrun_ticks=1, ramp_ticks=0)
    with pytest.raises(ValueError):
        machine(missing_ticks=0)


# ---------------------------------------------------------------------- stop with brakes, link checks

def test_controlled_stop_holds_until_settled_then_brakes_then_ramps():
    s, x = machine(ramp_ticks=4, hold_tolerance=1e-4, hold_max_ticks=100, brake_ticks=3), inputs()
    s.request_stop("SIGTERM", 10)
    scales, brakes = [], []
    errors = [1e-3, 5e-4, 2e-4, 5e-5] + [0.0] * 20      # |e1| falls below 1e-4 at the 4th stop tick
    k = 10
    while s.state == State.STOPPING:
        assert check(s, k, x) in (State.STOPPING, State.STOPPED)
        scales.append(s.ramp(k, errors[k - 10]))
        brakes.append(s.engage_brakes_now)
        if s.engage_brakes_now:
            x.enabled[:] = False     # the drives leave Operation Enabled once their brakes hold: not a fault
        k += 1
    # hold 3 ticks (error above tolerance), 3 brake ticks (the first tells the drives) at full torque,
    # then the ramp 3/4 .. 0
    assert scales == [1.0] * 3 + [1.0] * 3 + [0.75, 0.5, 0.25, 0.0]
    assert brakes == [False] * 3 + [True] + [False] * 6
    assert s.state == State.STOPPED and s.cause == Cause.STOP_REQUEST


def test_brake_phase_ends_once_every_drive_left_torque_on():
    s = machine(ramp_ticks=2, hold_tolerance=1e-4, hold_max_ticks=100, brake_ticks=50)
    s.request_stop("stop", 0)
    assert s.ramp(0, 0.0) == 1.0 and s.engage_brakes_now
    assert s.ramp(1, 0.0, released=False) == 1.0 and s.ramp(2, 0.0, released=False) == 1.0
    assert s.ramp(3, 0.0, released=True) == 0.5          # brakes hold: the ramp begins
    assert s.ramp(4, 0.0, released=True) == 0.0 and s.state == State.STOPPED


def test_hold_gives_up_after_hold_max_ticks():
    s, x = machine(ramp_ticks=1, hold_tolerance=1e-4, hold_max_ticks=5, brake_ticks=1), inputs()
    s.request_stop("stop", 0)
    brake_at = [k for k in range(20) if (s.ramp(k, 1.0), s.engage_brakes_now)[1]]
    assert brake_at == [5]


def test_not_enabled_still_faults_while_holding():
    s, x = machine(hold_tolerance=1e-4, hold_max_ticks=100, brake_ticks=3), inputs()
    s.request_stop("stop", 0)
    s.ramp(0, 1.0)
    x.enabled[4] = False
    assert check(s, 1, x) == State.FAULT and s.cause == Cause.NOT_ENABLED


def test_lost_link_faults_at_once_with_the_protocols_words():
    s, x = machine(), inputs()
    x.alive[3] = False
    assert check(s, 7, x) == State.FAULT and s.cause == Cause.HEARTBEAT_LOST
    assert s.reason == "joint 4 lost: Quick Stop Active (statusword 0x0217) on drive 3"


def test_duplicate_feedback_faults_after_missing_ticks_consecutive_ticks():
    s, x = machine(missing_ticks=3), inputs()
    x.duplicate[1] = True
    assert check(s, 0, x) == State.RUN
    x.duplicate[1] = False                   # one clean tick: a glitch, the count starts again
    assert check(s, 1, x) == State.RUN
    x.duplicate[1] = True
    assert check(s, 2, x) == State.RUN
    x.duplicate[1], x.missing[1] = False, True     # a stale tick: no evidence either way, the count stays
    assert check(s, 3, x) == State.RUN
    x.duplicate[1], x.missing[1] = True, False
    assert [check(s, k, x) for k in (4, 5)] == [State.RUN, State.FAULT]
    assert s.cause == Cause.DUPLICATE and s.reason.startswith("joint 2: its feedback came twice a tick in 3 ")


def test_stop_now_before_any_torque():
    s = machine()
    assert s.stop_now("SIGTERM during start-up", 0) == State.STOPPED and s.ramp(0) == 0.0
