"""The safety state machine, one transition per test, driven with hand-made per-tick inputs.

The inputs are the drive layer's protocol-neutral :class:`Feedback` (no protocol bits here)."""

from __future__ import annotations

import math
import numpy as np
import pytest

from stoftsmc_daemon.safety import Cause, Safety, State
from stoftsmc_drivers.base import EventKind, Feedback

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
