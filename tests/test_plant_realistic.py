"""The realistic plant profile: each drive/arm effect against hand-derived values, determinism,
config errors, and the one-tick delay's marginal loop oscillating in closed loop (and its fix)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import load_config, parse_config
from stoftsmc_daemon.control.metrics import tracking_metrics
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.plant import Plant, PlantConfig
from stoftsmc_daemon.simulate import simulate
from tests.helpers.configs import UR5
from tests.helpers.rigid import rigid_ur5

CFG = rigid_ur5()    # the effects one by one on rigid joints; the elastic ones are asked for by name
Q0 = CFG.robot.initial_position


def plant(**changes) -> Plant:
    pc = CFG.plant.model_copy(update=dict(velocity_noise=0.0, **changes))
    return Plant(RobotModel("ur5", pc.mass_scale, pc.inertia_scale), pc, CFG.h, None, 0)


def test_shipped_profile_and_its_defaults():
    pc = CFG.plant
    assert pc.profile == "realistic" and pc.delay_ticks == 1 and not pc.elastic
    assert load_config(UR5).plant.elastic          # the shipped realistic profile bends
    assert PlantConfig().profile == "ideal" and PlantConfig().delay_ticks == 0   # no plant section: today's plant
    assert PlantConfig(actuation_delay_ticks=3).delay_ticks == 3
    assert PlantConfig(profile="realistic", actuation_delay_ticks=0).delay_ticks == 0


@pytest.mark.parametrize("edit, message", [
    (dict(profile="real"), r"plant\.profile: expected one of realistic, ideal, got 'real'"),
    (dict(actuation_delay_ticks=1.5), r"plant\.actuation_delay_ticks: expected an integer"),
    (dict(current_bandwidth_hz=0), r"plant\.current_bandwidth_hz: expected > 0, got 0"),
    (dict(stiction=[3, 3, 2.2, 0.1, 0.6, 0.3]), r"plant: stiction\[3\] 0\.1 N·m is below coulomb\[3\] 0\.4"),
    (dict(joint_stiffness=[1, 2, 3]), r"plant\.joint_stiffness: expected 6 numbers"),
    (dict(typo=1), r"plant\.typo: unknown key \(allowed here: .*actuation_delay_ticks"),
])
def test_config_errors_name_the_key(edit, message):
    data = yaml.safe_load(UR5.read_text())
    data["plant"].update(edit)
    with pytest.raises(ConfigError, match=message):
        parse_config(data)


def test_discrete_integrator_is_refused_for_the_realistic_profile():
    with pytest.raises(ConfigError, match=r"plant\.integrator: 'discrete' .* profile: ideal"):
        plant(integrator="discrete")


@pytest.mark.parametrize("profile", ["ideal", "realistic"])
def test_actuation_delay_shifts_the_torque_by_whole_ticks(profile):
    # d = 2 fed a, b, c, ... equals d = 0 fed hold, hold, a, b, ...: bit for bit
    late, now = plant(profile=profile, actuation_delay_ticks=2), plant(profile=profile, actuation_delay_ticks=0)
    late.reset(Q0)
    now.reset(Q0)
    hold = late.model.gravity(late.q).copy()
    rng = np.random.default_rng(3)
    taus = [hold + rng.normal(0, 5, 6) for _ in range(20)]
    for k in range(20):
        late.step(taus[k])
        now.step(hold if k < 2 else taus[k - 2])
        assert np.array_equal(late.q, now.q) and np.array_equal(late.v, now.v)
        assert np.array_equal(late.tau_acting, hold if k < 2 else taus[k - 2])


def test_advance_then_latch_is_step_so_a_drive_can_move_the_arm_before_the_setpoint_comes():
    # d = 1: the tick's motion is the previous setpoint's; latching after advancing gives the same bits
    a, b = plant(profile="realistic", actuation_delay_ticks=1), plant(profile="realistic", actuation_delay_ticks=1)
    a.reset(Q0)
    b.reset(Q0)
    hold = a.model.gravity(a.q).copy()
    rng = np.random.default_rng(4)
    for _ in range(15):
        tau = hold + rng.normal(0, 5, 6)
        a.step(tau)
        b.advance()
        b.latch(tau)
        assert np.array_equal(a.q, b.q) and np.array_equal(a.v, b.v) and np.array_equal(a.tau_acting, b.tau_acting)


def test_current_loop_is_a_first_order_lag_of_its_bandwidth():
    # exact step per substep: after one tick the loop has covered 1 − exp(−2π f h) of a step
    p = plant(profile="realistic", actuation_delay_ticks=0, current_bandwidth_hz=200.0)
    p.reset(Q0)
    hold = p.model.gravity(p.q).copy()
    p.step(hold + 10.0)
    np.testing.assert_allclose(p._s[0 + 2], hold + 10.0 * (1.0 - math.exp(-2 * math.pi * 200.0 * CFG.h)),
                               rtol=0, atol=1e-9)


def test_gravity_hold_is_an_equilibrium_rigid_and_elastic():
    for elastic in (False, True):
        p = plant(profile="realistic", actuation_delay_ticks=1, elastic_joints=elastic)
        p.reset(Q0)
        hold = p.model.gravity(p.q).copy()
        for _ in range(300):
            p.step(hold)
        assert np.max(np.abs(p.q - Q0)) < 1e-9 and np.max(np.abs(p.v)) < 1e-9
        deflection = p.motor_position - p.q     # spring preloaded by the holding torque: g / k
        np.testing.assert_allclose(deflection, hold / CFG.plant.joint_stiffness if elastic else 0.0, atol=1e-12)


def test_stiction_holds_below_breakaway_and_slips_above():
    # joint 6 (flange rotation) has ~no gravity torque; breakaway 0.3 N·m, kinetic 0.2 N·m
    for extra, moves in ((0.28, False), (0.35, True)):
        p = plant(profile="realistic", actuation_delay_ticks=0, current_bandwidth_hz=1e5)
        p.reset(Q0)
        hold = p.model.gravity(p.q).copy()
        tau = hold.copy()
        tau[5] += extra
        for _ in range(200):
            p.step(tau)
        assert (abs(p.v[5]) > 1e-3) == moves, (extra, p.v[5])
        if not moves:
            assert p.v[5] == 0.0 and p.q[5] == Q0[5]     # stuck exactly, no creep


def test_drive_velocity_is_the_filtered_encoder_difference():
    p = plant(profile="realistic", actuation_delay_ticks=0, coulomb=np.zeros(6), stiction=np.zeros(6),
              viscous=np.zeros(6))
    p.reset(Q0, v0=np.full(6, 0.2))
    hold = p.model.gravity(Q0).copy()
    for _ in range(50):
        p.step(hold)
    _, vm = p.measure()
    res = 2 * math.pi / CFG.plant.motor_encoder_counts_per_rev
    # one count per substep of difference noise, through the 500 Hz filter (gain 0.27 per substep)
    assert np.all(np.abs(vm - p.v) < res / p.dt) and not np.array_equal(vm, p.v)
    ideal = plant(profile="realistic", actuation_delay_ticks=0, velocity_estimate="ideal")
    ideal.reset(Q0, v0=np.full(6, 0.2))
    assert np.array_equal(ideal.measure()[1], ideal.v)


def test_torque_ripple_modulates_the_torque_with_position():
    p = plant(profile="realistic", actuation_delay_ticks=0, torque_ripple=0.5, torque_ripple_periods=4.0,
              current_bandwidth_hz=1e6)
    flat = plant(profile="realistic", actuation_delay_ticks=0, current_bandwidth_hz=1e6)
    for x in (p, flat):
        x.reset(Q0)
        x.step(x.model.gravity(Q0) + 1.0)
    # joint 1 at q = 0: sin(4·0) = 0 -> no change at the first substep, then it grows with q;
    # the ripple's effect is second order over one tick, so compare the velocity gain to the flat one
    assert not np.array_equal(p.v, flat.v)


def test_realistic_runs_are_bit_identical_for_a_seed():
    a = simulate(CFG, "III", duration=0.3, seed=5)
    b = simulate(CFG, "III", duration=0.3, seed=5)
    for name in ("q", "e1", "tau", "z3"):
        assert np.array_equal(getattr(a, name), getattr(b, name))


def _metrics(cfg, duration=2.0):
    res = simulate(cfg, "I", duration=duration)
    return {k: np.asarray(v) for k, v in tracking_metrics(res.e1, res.tau, res.saturated).items()}


def test_one_tick_delay_with_lambda_zero_oscillates_and_relaxation_fixes_it():
    # check-config [6]: STO-FTSMC at d = 1, lambda 0 has radius 1.235 (the paper's deadbeat
    # surface on a delayed plant: z² − z + 1 without the observer); lambda 0.9: 0.997.
    bad = _metrics(CFG.with_controller(relaxation=0.0, law="sto-ftsmc"))
    good = _metrics(CFG.with_controller(relaxation=0.9, law="sto-ftsmc"))
    print("lambda 0:", np.round(bad["chatter_nm"], 1), np.round(bad["saturated_fraction"], 3))
    print("lambda 0.9:", np.round(good["chatter_nm"], 1), np.round(good["mae_deg"], 4))
    assert np.all(bad["chatter_nm"][:3] > 40.0) and np.all(bad["saturated_fraction"][:3] > 0.2)
    assert np.all(good["chatter_nm"][:3] < 15.0) and np.all(good["saturated_fraction"] < 0.01)
    assert np.all(good["mae_deg"] < 0.01)
    # and without the delay the paper's lambda = 0 is fine on the same realistic plant
    pc = CFG.plant.model_copy(update=dict(actuation_delay_ticks=0))
    none = _metrics(dataclasses.replace(CFG, plant=pc).with_controller(relaxation=0.0, law="sto-ftsmc"))
    assert np.all(none["saturated_fraction"] < 0.01) and np.all(none["mae_deg"] < 0.01)
