"""The simulated drive's holding brake (stoftsmc_drivers/sim/brake.py), the plant holding braked joints, and the
master's heartbeat consumer (stoftsmc_drivers/cia402/heartbeat.py): hand-counted SYNCs and timestamps."""

from __future__ import annotations

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.bus_config import BrakeConfig
from stoftsmc_drivers.cia402.frames import NmtState, State
from stoftsmc_drivers.cia402.heartbeat import HeartbeatConsumer
from stoftsmc_drivers.sim.brake import DriveBrake

OE, SO, QS = State.OPERATION_ENABLED, State.SWITCHED_ON, State.QUICK_STOP_ACTIVE


def test_release_takes_release_ticks_after_enable():
    b = DriveBrake(engage_ticks=2, release_ticks=3)
    assert b.step(SO, OE) == OE and b.closed and not b.set_brake     # torque on, brake commanded open
    assert [(b.step(OE, OE), b.closed)[1] for _ in range(3)] == [True, True, False]


def test_controlled_exit_keeps_torque_until_the_brake_holds():
    b = DriveBrake(engage_ticks=2, release_ticks=0)
    b.step(SO, OE)
    assert not b.closed
    # disable operation: the drive stays Operation Enabled (torque on) for the 2 engage SYNCs
    assert [b.step(OE, SO) for _ in range(3)] == [OE, OE, SO]
    assert b.closed and b.set_brake


def test_quick_stop_drops_torque_at_once_and_the_brake_closes_later():
    b = DriveBrake(engage_ticks=2, release_ticks=0)
    b.step(SO, OE)
    assert b.step(OE, QS) == QS and b.set_brake and not b.closed
    b.step(QS, State.SWITCH_ON_DISABLED)
    assert not b.closed
    b.step(State.SWITCH_ON_DISABLED, State.SWITCH_ON_DISABLED)
    assert b.closed


def test_brake_config_in_ticks_rounds_up():
    cfg = BrakeConfig(engage_s=0.0301, release_s=[0.06, 0.06, 0.06, 0.01, 0.01, 0.0])
    assert cfg.ticks(0.01) == ([4] * 6, [6, 6, 6, 1, 1, 0])


@pytest.fixture(scope="module")
def plant():
    cfg = load_config(packaged_config("ur5.yaml"))
    return Plant.from_config(cfg)


def test_closed_brake_holds_under_gravity_and_open_without_torque_falls(plant):
    q0 = np.array([0.0, -1.2, 1.4, -1.6, -1.57, 0.0])
    held = np.array([False, True, False, False, False, False])       # only the shoulder's brake is closed
    plant.reset(q0)
    qm0 = plant.motor_position.copy() if plant.motor_position is not None else q0.copy()
    for _ in range(200):                                              # 0.2 s, no torque
        plant.step(np.zeros(6))
        plant.clamp_joints(held, q0, qm0)
    assert plant.q[1] == q0[1] and plant.v[1] == 0.0                  # held: not one bit of motion
    assert abs(plant.q[2] - q0[2]) > np.radians(1.0)                  # the elbow, brake open, fell


def test_heartbeat_consumer_times_out_and_latches():
    hb = HeartbeatConsumer(2, timeout_ms=100)
    alive = np.ones(2, dtype=bool)
    hb.start(0)
    hb.check(100_000_000, alive)                                      # 100 ms: not yet (> timeout is lost)
    assert alive.all()
    hb.on_heartbeat(0, NmtState.OPERATIONAL, 90_000_000)
    hb.check(150_000_000, alive)
    assert alive.tolist() == [True, False]
    assert hb.describe(1) == "heartbeat lost: none for 150 ms (consumer time 100 ms)"
    hb.on_heartbeat(1, NmtState.OPERATIONAL, 160_000_000)             # a late one does not revive it
    hb.check(170_000_000, alive)
    assert alive.tolist() == [True, False]


def test_heartbeat_consumer_state_other_than_operational_once_armed():
    hb = HeartbeatConsumer(1, timeout_ms=100)
    alive = np.ones(1, dtype=bool)
    hb.start(0)
    hb.on_heartbeat(0, NmtState.PRE_OPERATIONAL, 1_000_000)           # before NMT start took: ignored
    hb.check(2_000_000, alive)
    assert alive[0]
    hb.on_heartbeat(0, NmtState.OPERATIONAL, 3_000_000)
    hb.on_heartbeat(0, NmtState.BOOTUP, 4_000_000)                    # it reset
    hb.check(5_000_000, alive)
    assert not alive[0] and hb.describe(0) == "heartbeat reports BOOTUP (0x00), not OPERATIONAL"


@pytest.mark.parametrize("helper_priority", [1, 0])
def test_the_masters_heartbeat_thread_runs_where_the_helpers_do(helper_priority):
    """Started when the master opens, after the loop's real-time set-up, the heartbeat thread inherited the
    loop's SCHED_FIFO 50 and its pinned CPU; now it runs at realtime.helper_priority (0: SCHED_OTHER), off
    the loop's CPU, as the port's and the live view's threads do."""
    from tests.helpers.realtime_main import helper_threads_under_a_realtime_main

    r = helper_threads_under_a_realtime_main("heartbeat", helper_priority)
    assert r["own"] == r["want_own"] and r["others"] == [], r
