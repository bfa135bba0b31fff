"""Closed-loop error dynamics with actuation delay (control/delay.py) against hand-derived values."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
import yaml

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.control import delay as D
from stoftsmc_daemon.control.laws import LAWS, linear_loops
from tests.helpers.configs import REPO, UR5

H = 1e-3


def test_e2_loop_with_one_tick_delay_and_lambda_zero_is_z2_minus_z_plus_1():
    # c1 = 0, exact z3, states [e1, e2, u(k-1)]: e1' = e1 + h e2, e2' = e2 - h u(k-1), u = e2/h.
    # det(zI - A) = (z - 1)(z(z - 1) + 1) = (z - 1)(z² - z + 1) = z³ - 2z² + 2z - 1
    A, names = D.closed_loop_matrix("exact-lsmc", D.JointLaw(h=H), 1)
    assert names == ["e1", "e2", "u1"]
    np.testing.assert_allclose(np.poly(A), [1.0, -2.0, 2.0, -1.0], atol=1e-12)
    ev = np.linalg.eigvals(A)
    for z in (cmath.exp(1j * math.pi / 3), cmath.exp(-1j * math.pi / 3)):   # |z| = 1: marginal
        assert np.min(np.abs(ev - z)) < 1e-9
    assert D.verdict(D.spectral_radius(A)) == "marginal"


def test_relaxation_moves_the_delayed_e2_loop_to_z2_minus_z_plus_1_minus_lambda():
    # (z - 1)(z² - z + (1 - λ)); λ = 0.75: z² - z + 0.25 = (z - 0.5)²
    A, _ = D.closed_loop_matrix("exact-lsmc", D.JointLaw(h=H, lam=0.75), 1)
    np.testing.assert_allclose(np.poly(A), np.poly([1.0, 0.5, 0.5]), atol=1e-12)


def test_sto_lsmc_without_delay_is_lambda_surface_and_eq13_observer():
    # d = 0: s' = λ s − h x̃3, e1' = (1 − h c1) e1 + h s, x̃' = A13 x̃ (triangular), so
    # eig = {λ, 1 − h c1} ∪ eig([[1 − L3, h], [−L4, 1]]); L3 = 1, L4 = 400: z² − z + 0.4 = 0,
    # z = 0.5 ± j sqrt(0.15)
    p = D.JointLaw(h=H, c1=200.0, lam=0.3, L3=1.0, L4=400.0)
    A, _ = D.closed_loop_matrix(LAWS["sto-lsmc"], p, 0)
    want = [0.3, 0.8, 0.5 + 1j * math.sqrt(0.15), 0.5 - 1j * math.sqrt(0.15)]
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(want), atol=1e-9)


@pytest.mark.parametrize("d", [1, 2])
def test_compensated_law_keeps_the_undelayed_poles_and_adds_zeros(d):
    # Prediction over the pipeline with the STO fed the acting torque: the observer runs on its
    # own (eq. 13) and the predicted surface obeys s(k+d+1) = λ s(k+d) -> same poles as d = 0, plus d zeros.
    p = D.JointLaw(h=H, c1=200.0, lam=0.3, L3=1.0, L4=400.0)
    ev = np.linalg.eigvals(D.closed_loop_matrix(LAWS["sto-lsmc-dc"], p, d)[0])
    nonzero = np.sort_complex(ev[np.abs(ev) > 1e-6])
    want = [0.3, 0.8, 0.5 + 1j * math.sqrt(0.15), 0.5 - 1j * math.sqrt(0.15)]
    np.testing.assert_allclose(nonzero, np.sort_complex(want), atol=1e-6)
    assert np.sum(np.abs(ev) <= 1e-6) == d
    # the uncompensated law with the same gains leaves the unit circle
    assert D.spectral_radius(D.closed_loop_matrix(LAWS["sto-lsmc"], p, d)[0]) > 1.0


def test_computed_torque_characteristic_polynomial_by_hand():
    # d = 0: e2' = e2 − h (Kp e1 + Kd e2): z² − (2 − h Kd) z + (1 − h Kd + h² Kp)
    kp, kd = 400.0, 40.0
    A, _ = D.closed_loop_matrix(LAWS["computed-torque"], D.JointLaw(h=H, kp=kp, kd=kd), 0)
    np.testing.assert_allclose(np.poly(A), [1.0, -(2 - H * kd), 1 - H * kd + H * H * kp], atol=1e-12)


def test_dem_is_exact_without_delay():
    # d = 0: z3 = d exactly (eq. 32), so the loop is {λ, 1 − h c1} and the stored input's 0
    A, _ = D.closed_loop_matrix(LAWS["dem-ftsmc"], D.JointLaw(h=H, c1=200.0, lam=0.5), 0)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A).real), [0.0, 0.5, 0.8], atol=1e-12)


def test_shipped_default_law_is_stable_at_the_shipped_delay_and_lambda_zero_is_not():
    # the rigid laws' table: on rigid joints (sto-ftsmc-ej, the elastic default, has no linear model here)
    for path in (UR5, REPO / "config" / "demo.yaml"):
        cfg = load_config(path)
        if cfg.controller.law == "sto-ftsmc-ej":
            cfg = cfg.with_controller(law="sto-ftsmc-dc")
        rep = D.delay_report(cfg.gains(), cfg.h, cfg.controller.relaxation, np.ones(6), linear_loops())
        assert rep[cfg.controller.law][cfg.controller.actuation_delay_ticks]["verdict"] == "stable", path
        rep0 = D.delay_report(cfg.gains(), cfg.h, 0.0, np.ones(6), linear_loops())
        assert rep0["sto-ftsmc"][1]["verdict"] == "unstable"
        assert rep0["sto-ftsmc-dc"][1]["verdict"] == "stable"   # the compensated default at lambda = 0 too


def _sto_law_radius(h, c1, lam, L3, L4, d):
    """Spectral radius of the paper's STO laws' loop (STO-LSMC; STO-FTSMC's linear part is it with FTSMC's
    C1) at a d-tick delay: the largest |root| of its characteristic polynomial, the loop written out here
    from eqs. 7, 12/13 and 33 (not with control/delay.py's builder). v = u + disturbance (it cancels):

        v(k)  = [(1 + h c1 − λ) e2 + (1 − λ) c1 e1] / h + x̃3
        e1'   = e1 + h e2,        e2' = e2 − h v(k − d)
        x̃2'  = (1 − L3) x̃2 + h x̃3 + h (v(k − d) − v(k)),        x̃3' = x̃3 − L4 x̃2

    states [e1, e2, v(k−1) .. v(k−d), x̃2, x̃3]."""
    n = 4 + d
    i2, i3 = 2 + d, 3 + d
    v = np.zeros(n)
    v[0], v[1], v[i3] = (1 - lam) * c1 / h, (1 + h * c1 - lam) / h, 1.0
    acting = v if d == 0 else np.eye(n)[1 + d]
    A = np.zeros((n, n))
    A[0, 0], A[0, 1] = 1.0, h
    A[1] = np.eye(n)[1] - h * acting
    if d:
        A[2] = v
        for j in range(1, d):
            A[2 + j, 1 + j] = 1.0
    A[i2] = (1 - L3) * np.eye(n)[i2] + h * np.eye(n)[i3] + h * (acting - v)
    A[i3] = np.eye(n)[i3] - L4 * np.eye(n)[i2]
    return float(np.abs(np.roots(np.poly(A))).max())


def _tuned():
    """ur5.yaml's h, relaxation and tuned STO-FTSMC gains, read from the file."""
    y = yaml.safe_load(UR5.read_text())
    g = y["gains"][y["controller"]["gains"]]
    return dict(h=y["h"], c1=g["ftsmc"]["C1"], L3=g["sto"]["L3"], L4=g["sto"]["L4"]), y["controller"]["relaxation"]


def test_the_hand_written_loop_matches_the_lambda_and_c1_poles_without_delay():
    # d = 0: eig = {λ, 1 − h c1} ∪ eig([[1 − L3, h], [−L4, 1]]) (see above); L3 = 0.7, L4 = 200:
    # z² − 1.3 z + (0.3 + 0.2) = 0 -> |z|² = 0.5; so the radius is max(λ, 0.8, 0.7071) = 0.8 for λ < 0.8
    p, _lam = _tuned()
    assert _sto_law_radius(lam=0.0, d=0, **p) == pytest.approx(0.8, abs=1e-12)


def test_check_config_prints_the_delay_table_and_flags_an_unstable_default(tmp_path, capsys):
    data = yaml.safe_load(UR5.read_text())
    data["plant"]["elastic_joints"] = False      # rigid joints: law auto is sto-ftsmc-dc
    rigid = tmp_path / "rigid.yaml"
    rigid.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(rigid)]) == 0
    out = capsys.readouterr().out
    assert "[6] actuation delay" in out
    assert "configured law sto-ftsmc-dc at the controller's delay 1: radius 0.9000, stable: ok" in out
    data["controller"].update(relaxation=0.0, law="sto-ftsmc")
    bad = tmp_path / "lam0.yaml"
    bad.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(bad)]) == 0     # a report, not a validation error
    out = capsys.readouterr().out
    p, _lam = _tuned()
    r = _sto_law_radius(lam=0.0, d=1, **p)
    assert r > 1.0 and f"configured law sto-ftsmc at the controller's delay 1: radius {r:.4f}, UNSTABLE" in out


def test_unmodelled_inertia_destabilises_the_compensated_loop_at_low_lambda():
    # joint 6 of the realistic plant: model 0.017 kg·m², true 1.2·0.017 + 0.045 (motor) -> gain ≈ 0.26
    p = dict(h=H, c1=200.0, L3=1.0, L4=400.0, gain=0.26)
    assert D.spectral_radius(D.closed_loop_matrix(LAWS["sto-ftsmc-dc"], D.JointLaw(lam=0.5, **p), 1)[0]) > 1.0
    assert D.spectral_radius(D.closed_loop_matrix(LAWS["sto-ftsmc-dc"], D.JointLaw(lam=0.9, **p), 1)[0]) < 0.99


def test_check_config_json_has_the_delay_radii(tmp_path, capsys):
    out = tmp_path / "cc.json"
    assert main(["check-config", str(UR5), "--json", str(out)]) == 0
    capsys.readouterr()
    import json

    doc = json.loads(out.read_text())
    row = doc["delay"]["sto-ftsmc"]
    assert set(row) == {"0", "1", "2"}
    p, lam = _tuned()
    assert row["1"]["verdict"] == "stable" and row["1"]["max"] == pytest.approx(_sto_law_radius(lam=lam, d=1, **p),
                                                                                abs=1e-9)
    assert len(row["1"]["radius"]) == 6 and doc["delay"]["dem-ftsmc"]["1"]["verdict"] == "unstable"


def test_the_registered_compensated_laws_carry_the_compensated_loop():
    # the registry's sto-lsmc-dc and an explicit compensated SlidingLoop give the same matrix
    p = D.JointLaw(h=H, c1=200.0, lam=0.3, L3=1.0, L4=400.0)
    A_reg, _ = D.closed_loop_matrix(LAWS["sto-lsmc-dc"], p, 1)
    A_loop, _ = D.closed_loop_matrix(D.SlidingLoop("lsmc", compensated=True), p, 1)
    np.testing.assert_array_equal(A_reg, A_loop)
    cfg = load_config(UR5)
    rep = D.delay_report(cfg.gains(), cfg.h, 0.0, np.ones(6),
                         {n: LAWS[n].linear for n in ("sto-ftsmc", "sto-ftsmc-dc")})
    p, _lam = _tuned()
    assert [rep["sto-ftsmc"][d]["max"] for d in D.DELAYS] == pytest.approx(
        [_sto_law_radius(lam=0.0, d=d, **p) for d in D.DELAYS], abs=1e-9)      # 0.8, 1.131, 1.312
    assert [round(rep["sto-ftsmc-dc"][d]["max"], 3) for d in D.DELAYS] == [0.8, 0.8, 0.8]
