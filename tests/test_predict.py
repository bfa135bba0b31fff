"""Delay-compensation kernels (control/predict.py) against hand-derived values, and the
compensated STO-FTSMC closed around the realistic plant with its one-tick drive delay."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control import predict as P
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.control.metrics import tracking_metrics
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.plant import Plant
from stoftsmc_daemon.reference.kinds import make_reference
from tests.helpers.rigid import rigid_ur5

H = 1e-3


def test_predict_ahead_one_and_two_ticks_by_hand():
    b = np.zeros((K.ROWS, 2))
    q = np.array([1.0, -2.0])
    b[K.V] = [0.5, 3.0]
    b[K.ZS3] = [0.25, -1.0]
    # d = 1: x1 = q + h v;  x2 = v + h (acc0 + z3)
    acc = np.array([[2.0, 4.0]])
    qh = np.zeros(2)
    P.predict_ahead(b, q, acc, 0.01, qh)
    np.testing.assert_allclose(qh, [1.0 + 0.005, -2.0 + 0.03], rtol=0, atol=1e-15)
    np.testing.assert_allclose(b[K.V], [0.5 + 0.01 * 2.25, 3.0 + 0.01 * 3.0], rtol=0, atol=1e-15)
    # d = 2 from v = (0.5, 3): x1 = q + 2h v + h² (acc0 + z3); x2 = v + h (acc0 + acc1 + 2 z3)
    b[K.V] = [0.5, 3.0]
    acc = np.array([[2.0, 4.0], [-6.0, 8.0]])
    P.predict_ahead(b, q, acc, 0.01, qh)
    np.testing.assert_allclose(qh, [1.0 + 0.01 + 1e-4 * 2.25, -2.0 + 0.06 + 1e-4 * 3.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(b[K.V], [0.5 + 0.01 * (2.0 - 6.0 + 0.5), 3.0 + 0.01 * (4.0 + 8.0 - 2.0)],
                               rtol=0, atol=1e-15)


def test_extrapolate_reference_by_hand():
    qo, vo = np.zeros(1), np.zeros(1)
    P.extrapolate_reference(np.array([1.0]), np.array([2.0]), np.array([4.0]), 0.5, qo, vo)
    assert qo[0] == 1.0 + 1.0 + 0.5 and vo[0] == 2.0 + 2.0   # x + t v + t²/2 a; v + t a


def run_case_i(cfg, ctrl, duration):
    """Case I closed around the realistic plant; e1 from the measured position."""
    model = RobotModel(cfg.robot.urdf)
    plant = Plant.from_config(cfg, "I")
    q0 = cfg.robot.initial_position
    plant.reset(q0)
    ctrl.reset(q0)
    n_ticks = int(round(duration / cfg.h))
    times = np.arange(n_ticks) * cfg.h
    q_ref, v_ref, a_ref = make_reference(cfg.cases["I"].reference, q0, model=model, h=cfg.h,
                                         duration=duration).table(times)
    e1, tau, sat = np.zeros((n_ticks, 6)), np.zeros((n_ticks, 6)), np.zeros(n_ticks, dtype=np.int64)
    for k in range(n_ticks):
        qm, vm = plant.measure()
        e1[k] = q_ref[k] - qm
        tau[k] = ctrl.step(qm, vm, q_ref[k], v_ref[k], a_ref[k])
        assert np.array_equal(ctrl.out.e1, e1[k])      # the law reports the measured error, not the predicted
        sat[k] = ctrl.out.saturated
        plant.step(tau[k])
    return {k: np.asarray(v) for k, v in tracking_metrics(e1, tau, sat).items()}


def test_compensated_ftsmc_tracks_case_i_on_the_realistic_plant_with_one_tick_delay():
    # The shipped config: realistic plant (drive delay 1 tick, current loop, motor inertia unknown to
    # the law, stiction, filtered drive velocity), law auto -> sto-ftsmc-dc at the controller's delay 1.
    cfg = rigid_ur5()
    assert cfg.plant.profile == "realistic" and cfg.plant.delay_ticks == 1 and cfg.h == H
    assert cfg.controller.law == "sto-ftsmc-dc" and cfg.controller.actuation_delay_ticks == 1
    m = run_case_i(cfg, Controller.from_config(cfg, RobotModel(cfg.robot.urdf)), duration=6.0)
    print(f"MAE deg {np.round(m['mae_deg'], 5)}, chatter {np.round(m['chatter_nm'], 2)}, "
          f"saturated {np.round(m['saturated_fraction'], 4)}")
    assert np.all(m["mae_deg"] < 0.05)
    assert np.all(m["chatter_nm"][:3] < 15.0)
    assert np.all(m["saturated_fraction"] < 0.01)


@pytest.mark.parametrize("law, max_saturated", [("sto-ftsmc-dc", 0.05), ("sto-lsmc-dc", 0.06)])
def test_compensation_makes_lambda_zero_usable_when_the_model_knows_the_motor_inertia(law, max_saturated):
    # delay.py: the paper's law at d = 1, lambda = 0 has radius 1.235 (unstable); the compensated
    # one keeps the undelayed poles (0.8). With the motor inertia in the law's model (pinocchio
    # armature) the remaining mismatch is the 20 % link error, and lambda = 0 tracks to ~0.001 deg.
    # (Without it, joint 6's true inertia is ~3.8x the model's and the compensated loop's radius at
    # lambda = 0 is 1.01: tests/test_delay.py.)
    cfg = rigid_ur5().with_controller(relaxation=0.0, gains="tuned")
    model = RobotModel(cfg.robot.urdf, armature=cfg.plant.motor_inertia)
    m = run_case_i(cfg, Controller.from_config(cfg, model, law=law), duration=3.0)
    print(f"MAE deg {np.round(m['mae_deg'], 5)}, chatter {np.round(m['chatter_nm'], 2)}, "
          f"saturated {np.round(m['saturated_fraction'], 4)}")
    # measured (gains tuned): MAE ~0.0009 deg both; saturated at most 3.6 % (ftsmc-dc), 5.1 % (lsmc-dc,
    # its C1 = 300 is stiffer) of joint 2's ticks: lambda = 0 puts the velocity noise into the torque
    # (chatter 90-110 N·m on joints 1-2), which is why the default keeps lambda = 0.9
    assert np.all(m["mae_deg"] < 0.005)
    assert np.all(m["saturated_fraction"] < max_saturated)


def test_the_drives_armature_in_the_laws_model_gives_joint_6_a_margin_for_one_more_tick_of_delay():
    # The drives apply a setpoint two SYNCs late while the law compensates one. Joint 6's true
    # inertia is ~3.6x the URDF's at q0; the STO must estimate the missing inertia x acceleration
    # and, a tick later than designed, the wrist oscillates. robot.armature removes that mismatch.
    base = rigid_ur5()
    late = dataclasses.replace(base, plant=base.plant.model_copy(update=dict(actuation_delay_ticks=2)))
    assert late.plant.delay_ticks == 2 and late.controller.actuation_delay_ticks == 1
    armed = dataclasses.replace(late, robot=late.robot.model_copy(update=dict(armature=late.plant.motor_inertia)))
    maxe = {}
    for name, cfg in (("urdf", late), ("armature", armed)):
        m = run_case_i(cfg, Controller.from_config(cfg, RobotModel.of_robot(cfg.robot)), duration=6.0)
        maxe[name] = m["maxe_deg"]
    print({k: np.round(v, 4) for k, v in maxe.items()})
    # measured: J6 MAXE 0.73 deg with the URDF alone (the oscillation grows: 0.09 deg after 3 s), 0.011 deg
    # with the armature
    assert maxe["urdf"][5] > 0.2
    assert np.all(maxe["armature"] < 0.03)


def test_the_paper_law_at_lambda_zero_oscillates_with_the_one_tick_delay_and_the_compensated_one_does_not():
    # Same plant, gains and model (motor inertia known, so only the delay treatment differs):
    # sto-ftsmc's linear loop has radius 1.235 at d = 1, lambda = 0 and its error grows 10-50x.
    cfg = rigid_ur5().with_controller(relaxation=0.0, gains="tuned")
    model = RobotModel(cfg.robot.urdf, armature=cfg.plant.motor_inertia)
    paper = run_case_i(cfg, Controller.from_config(cfg, model, law="sto-ftsmc"), duration=1.0)
    dc = run_case_i(cfg, Controller.from_config(cfg, model, law="sto-ftsmc-dc"), duration=1.0)
    print(f"paper: MAE {np.round(paper['mae_deg'], 4)} chatter {np.round(paper['chatter_nm'], 1)}; "
          f"dc: MAE {np.round(dc['mae_deg'], 4)} chatter {np.round(dc['chatter_nm'], 1)}")
    # measured: paper MAE 0.009-0.058 deg, dc 0.0011-0.0012 deg on every joint
    assert np.min(paper["mae_deg"]) > 5 * np.max(dc["mae_deg"])
