"""What the simulated drives measure (bus.cia402.feedback), each encoder at its own resolution."""

import math

import numpy as np
import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import load_config, load_config_data, merge, parse_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_daemon.plant import plant_kernels as PK

LINK_RES = 2 * math.pi / 2**19        # rad per count of the 19-bit output encoder
MOTOR_RES = 2 * math.pi / 827392      # rad per count of the motor encoder, per joint turn (13 bit x gear 101)


def _plant(feedback, velocity_estimate="ideal"):
    cfg = load_config("ur5")
    over = {"plant": {"elastic_joints": True, "velocity_estimate": velocity_estimate, "velocity_noise": 0.0}}
    cfg = parse_config(merge(load_config_data(cfg.source), over), "elastic")
    model_plant = Plant.from_config(cfg)
    p = Plant(model_plant.model, cfg.plant, cfg.h, feedback=feedback)
    p.reset(np.array(cfg.robot.initial_position))
    return p


def test_dual_encoder_drive_reports_the_link_position_and_the_motor_encoder():
    p = _plant("dual")
    q, v = p.measure()
    # J2 at q0 = -1.2 rad: -1.2 * 2^19 / 2pi = -100131.63 -> count -100132 (an absolute encoder floors)
    assert q[1] == -100132 * LINK_RES
    # the motor side is ahead by the spring's deflection under gravity, g2/K = -37.5612/2.5e4 rad:
    # -1.2015024 rad * 827392 / 2pi = -158218.08 -> count -158219 of the motor encoder
    assert p.motor_measured[1] == pytest.approx(-158219 * MOTOR_RES, abs=1e-15)
    assert v[1] == 0.0
    p.step(np.array([0.0, -30.0, -15.0, 0.0, 0.0, 0.0]))   # under gravity the arm starts to move
    p.step(np.array([0.0, -30.0, -15.0, 0.0, 0.0, 0.0]))
    q, v = p.measure()
    s = p._s
    # velocity actual is the motor's (through the gear), not the link's: they differ while the spring swings
    assert np.array_equal(v, s[PK.S_VM]) and not np.allclose(v, p.v, atol=1e-6, rtol=0)
    assert np.array_equal(q, np.floor(p.q / LINK_RES) * LINK_RES)
    assert np.allclose(p.motor_measured, np.floor(s[PK.S_QM] / MOTOR_RES) * MOTOR_RES, atol=1e-15, rtol=0)


def test_single_encoder_drives_report_one_side_for_both():
    motor = _plant("motor")
    q, _ = motor.measure()
    assert q[1] == pytest.approx(-158219 * MOTOR_RES, abs=1e-15)      # the motor encoder, at its resolution
    link = _plant("link")
    for p in (motor, link):
        for _ in range(3):
            p.step(np.array([0.0, -30.0, -15.0, 0.0, 0.0, 0.0]))
    _, v = link.measure()
    assert np.array_equal(v, link.v)                                  # link encoder's velocity = the link's
    _, v = motor.measure()
    assert np.array_equal(v, motor._s[PK.S_VM])


def test_the_filtered_velocity_is_differenced_from_the_reporting_encoder():
    # at rest in equilibrium nothing counts; after a push the link-encoder drive's filter follows the link
    link, dual = _plant("link", "filtered"), _plant("dual", "filtered")
    tau = np.array([0.0, -10.0, -5.0, 0.0, 0.0, 0.0])
    for _ in range(20):
        link.step(tau)
        dual.step(tau)
    _, vl = link.measure()
    _, vd = dual.measure()
    assert vl[1] == pytest.approx(link.v[1], rel=0.3)      # 500 Hz first-order lag of the link's difference
    assert vl[1] != vd[1]                                  # the dual drive differences its motor encoder


def test_an_unknown_feedback_is_a_config_error():
    p = _plant("dual")
    with pytest.raises(ConfigError, match=r"bus\.cia402\.feedback: expected one of dual, link, motor, got 'both'"):
        Plant(p.model, p.cfg, p.h, feedback="both")
