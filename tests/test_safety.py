"""The safety state machine, one transition per test, driven with hand-made per-tick inputs."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from stoftsmc_daemon.safety import Cause, Safety, State

N = 6
ENABLED = 0x0237  # Operation Enabled + remote


def machine(**kw):
    args = dict(missing_ticks=3, overrun_ticks=5, ramp_ticks=4)
    args.update(kw)
    return Safety(-np.ones(N), np.ones(N), 2 * np.ones(N), **args)


def inputs():
    return SimpleNamespace(q=np.zeros(N), v=np.zeros(N), sw=np.full(N, ENABLED, np.uint16),
                           missing=np.zeros(N, bool), emcy=[], overruns=0)


def check(s, k, x):
    return s.check_input(k, x.q, x.v, x.sw, x.missing, x.emcy, x.overruns)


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
    reset = SimpleNamespace(is_reset=True, code=0)
    x.emcy = [reset]
    assert check(s, 0, x) == State.RUN
    err = type("E", (), {"is_reset": False, "code": 0x2310, "__str__": lambda self: "EMCY 0x2310 over-current"})()
    x.emcy = [reset, err]
    assert check(s, 1, x) == State.FAULT
    assert s.cause == Cause.EMCY and "0x2310" in s.reason


def test_leaving_operation_enabled_faults_unless_drive_missing():
    s, x = machine(), inputs()
    x.sw[4] = 0x0217                          # Quick Stop Active
    x.missing[4] = True                       # stale statusword: not judged
    assert check(s, 0, x) == State.RUN
    x.missing[4] = False
    assert check(s, 1, x) == State.FAULT
    assert s.cause == Cause.NOT_ENABLED and "joint 5" in s.reason and "0x0217" in s.reason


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
    assert s.fault(Cause.EMCY, "late", 21) == State.STOPPED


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
