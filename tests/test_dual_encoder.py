"""Dual-encoder drives on the bus: the motor encoder's 0x60E4:01 in TPDO3, decoded by the master.

The CiA 402 master and the simulated drive back to back (python-can ``virtual``, the drive in a
thread) with ur5.yaml's realistic elastic plant behind it. At rest with the brakes closed the
motor side is held and each link hangs on its spring under gravity: the master's ``fb.q_motor``
(0x60E4:01, 827392 counts per joint turn) and ``fb.q`` (0x6064, 2^19) differ by that deflection.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.master import DriveMaster
from stoftsmc_drivers.sim.drive import SimDrive
from tests.helpers.drive_rig import make_config

MOTOR_RAD = 2 * np.pi / 827392      # drive_rig's drives: bus.drives[].motor_counts_per_rev default
LINK_RAD = 2 * np.pi / 2**19


def _pair(tag: str, **cia402):
    cfg = make_config("virtual", (f"de0-{tag}", f"de1-{tag}"), heartbeat_consumer_ms=3000, cia402=cia402)
    plant = Plant.from_config(cfg, "I")
    plant.reset(np.array(cfg.robot.initial_position, dtype=float))
    sim = SimDrive(cfg.bus, cfg.h, plant)
    sim.open()
    stop = threading.Event()
    thread = threading.Thread(target=sim.run, kwargs={"stop": stop}, daemon=True)
    thread.start()
    m = DriveMaster(cfg.bus, cfg.h)
    m.open()
    m.configure()

    def close():
        m.close()
        stop.set()
        thread.join(5.0)
        sim.close()
    return m, plant, close


def _ticks(m, n: int):
    for _ in range(n):
        m.sync()
        fb = m.collect(time.monotonic_ns() + 500_000_000)
        m.write(np.zeros(m.n))
    return fb


def test_master_reads_the_motor_encoder_beside_the_link_encoder():
    m, plant, close = _pair("two")
    try:
        fb = _ticks(m, 5)
        assert not fb.missing.any()
        # the held motor side and the sagging link, each in whole counts of its own encoder (passed: floor)
        assert np.allclose(fb.q_motor, np.floor(plant.motor_position / MOTOR_RAD) * MOTOR_RAD, rtol=0, atol=1e-12)
        assert np.allclose(fb.q, np.floor(plant.q / LINK_RAD) * LINK_RAD, rtol=0, atol=1e-12)
        deflection = fb.q_motor - fb.q
        assert np.allclose(deflection, plant.motor_position - plant.q, rtol=0, atol=MOTOR_RAD + LINK_RAD)
        # J2 under gravity at q0: 0.086 deg (docs/elastic-joints.md), some 200 motor counts
        assert abs(np.degrees(deflection[1])) == pytest.approx(0.086, abs=0.01)
        assert m.feedback.counters.total_bad() == 0
    finally:
        close()


def test_without_the_motor_position_pdo_q_motor_is_nan_and_tpdo1_alone_completes_a_tick():
    m, _plant, close = _pair("one", motor_position_pdo=False)
    try:
        fb = _ticks(m, 3)
        assert not fb.missing.any() and np.isnan(fb.q_motor).all()
    finally:
        close()
