"""The two-mass joint analysis (check-config [6], elastic joints) against hand-derived motion and closed-loop sims."""

import math

import numpy as np
import pytest

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config, load_config_data, merge, parse_config
from stoftsmc_daemon.control import twomass as T
from stoftsmc_daemon.control.laws import LAWS
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.simulate import simulate
from tests.helpers.configs import UR5


def test_plant_step_is_the_exact_two_mass_motion():
    # free motion from a deflection d0: the centre of mass stays, d(t) = d0 cos(w t), w² = K (1/M + 1/J)
    p = T.TwoMassJoint(h=1e-3, link_inertia=2.0, motor_inertia=0.5, stiffness=2.5e4, c1=0, lam=0, L3=0, L4=0,
                       law_inertia=2.0)
    Ad, Bd = T.plant_step(p)
    x = Ad @ np.array([0.0, 0.0, 1e-3, 0.0])        # q, v, qm, vm: the motor 1 mrad ahead
    w = math.sqrt(2.5e4 * (1 / 2.0 + 1 / 0.5))
    assert x[2] - x[0] == pytest.approx(1e-3 * math.cos(w * 1e-3), rel=1e-12)
    assert 2.0 * x[0] + 0.5 * x[2] == pytest.approx(0.5 * 1e-3, rel=1e-12)
    # a held torque on the motor: the centre of mass accelerates at tau / (M + J) (v_cm(h) = tau h / (M + J))
    x = Bd * 10.0
    assert (2.0 * x[1] + 0.5 * x[3]) / 2.5 == pytest.approx(10.0 * 1e-3 / 2.5, rel=1e-12)


def _cfg(scale):
    k = [2.5e4 * scale] * 3 + [5e3 * scale] * 3
    over = {"robot": {"joint_stiffness": k}, "plant": {"joint_stiffness": k}}
    return parse_config(merge(load_config_data(UR5), over), str(UR5))


def _analysis(cfg):
    r = cfg.robot
    m = np.diag(RobotModel.of_robot(r).mass_matrix(np.asarray(r.initial_position))).copy()
    return T.report(LAWS, cfg.gains(), cfg.h, cfg.controller.relaxation, m, r.motor_inertia, r.joint_stiffness,
                    r.armature, 1)


@pytest.mark.parametrize("scale, ej_stable", [(0.5, True), (1.0, True), (100.0, False)])
def test_the_analysis_predicts_the_closed_loop_at_three_stiffnesses(scale, ej_stable):
    cfg = _cfg(scale)
    rep = _analysis(cfg)
    # measured radii: sto-ftsmc-dc 1.41-1.52 (x0.5, x1), 1.25 (x100); sto-ftsmc-ej 0.975-0.986, 1.076 (x100)
    assert rep["sto-ftsmc-dc"]["verdict"] == "unstable"
    assert (rep["sto-ftsmc-ej"]["verdict"] == "stable") == ej_stable
    sims = {law: simulate(cfg, "I", law=law, duration=1.0) for law in ("sto-ftsmc-ej", "sto-ftsmc-dc")}
    sat = {law: max(np.mean((r.saturated >> i) & 1) for i in range(6)) for law, r in sims.items()}
    mae = {law: np.degrees(np.abs(r.q_ref - r.q_true).mean(axis=0)).max() for law, r in sims.items()}
    print(scale, sat, mae)
    # measured (1 s): the -dc law 92-96 % saturated at every stiffness; sto-ftsmc-ej 0 % and <= 0.0043 deg
    # at x0.5 and x1, 58 % and 0.85 deg at x100 (its J1-J3 loop, radius 1.04-1.08)
    assert sat["sto-ftsmc-dc"] > 0.5
    if ej_stable:
        assert sat["sto-ftsmc-ej"] < 0.01 and mae["sto-ftsmc-ej"] < 0.013
    else:
        assert sat["sto-ftsmc-ej"] > 0.2 and mae["sto-ftsmc-ej"] > 0.1


@pytest.mark.parametrize("scale, stable", [(0.5, True), (1.0, True), (100.0, False)])
def test_the_analysis_predicts_the_motor_only_law_at_three_stiffnesses(scale, stable):
    # sto-ftsmc-ej-motor closes its loop on θm (q̂ = θm linearised); the sims run it on motor-only drives
    cfg = _cfg(scale)
    rep = _analysis(cfg)["sto-ftsmc-ej-motor"]
    # measured radii: 0.9936 (x0.5), 0.9826 (x1), 1.0782 (x100, J1-J3 1.035-1.078)
    assert (rep["verdict"] == "stable") == stable
    res = simulate(cfg, "I", law="sto-ftsmc-ej-motor", duration=1.0, feedback="motor")
    sat = max(np.mean((res.saturated >> i) & 1) for i in range(6))
    mae = np.degrees(np.abs(res.q_ref - res.q_true).mean(axis=0)).max()
    print(scale, sat, mae)
    # measured (1 s): 0 % saturated and 0.0358 / 0.0205 deg at most (J2) at x0.5 / x1; 61.6 % and 0.84 deg at
    # x100. Stable: the 0.05 deg for a motor-side encoder (under 3x the measured)
    if stable:
        assert sat < 0.01 and mae < 0.05
    else:
        assert sat > 0.2 and mae > 0.1


def test_check_config_prints_the_elastic_table(capsys):
    assert main(["check-config", str(UR5)]) == 0
    out = capsys.readouterr().out
    assert "elastic joints (robot.joint_stiffness, robot.motor_inertia" in out
    assert "configured law sto-ftsmc-ej on elastic joints: radius 0.9754, stable: ok" in out
    elastic = out[out.index("elastic joints (robot"):]
    row = next(ln for ln in elastic.splitlines() if ln.strip().startswith("sto-ftsmc-ej-motor"))
    assert row.split()[-1] == "ok" and float(row.split()[-2]) == pytest.approx(0.9826, abs=1e-4)
    row = next(ln for ln in out.splitlines() if ln.strip().startswith("sto-ftsmc-dc") and "UNST" in ln)
    assert float(row.split()[-2]) == pytest.approx(1.5212, abs=1e-4)


def test_no_spring_in_the_model_no_table(capsys, tmp_path):
    import yaml

    data = yaml.safe_load(UR5.read_text())
    data["robot"]["joint_stiffness"] = None
    p = tmp_path / "rigid.yaml"
    p.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(p)]) == 0
    assert "elastic joints (robot" not in capsys.readouterr().out
    assert load_config(p).controller.law == "sto-ftsmc-dc"
