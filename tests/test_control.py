"""The control core against hand-derived values (paper equation numbers in each test)."""

import math

import numpy as np
import pytest

from stoftsmc_daemon.config import GainSet, StoGains
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.control.laws.computed_torque import CtcGains
from stoftsmc_daemon.control.laws.pd_gravity import PdGains
from stoftsmc_daemon.control.laws.sto_ftsmc import FtsmcGains
from stoftsmc_daemon.control.laws.sto_lsmc import LsmcGains

N = 6


class LinearModel:
    """A stand-in arm: M = m·I, nle = c (constant), g = c, aba = (τ − c)/m."""

    def __init__(self, m=2.0, c=3.0):
        self.n, self.m, self.c = N, m, c

    def mass_matrix(self, q):
        return self.m * np.eye(N)

    def nle(self, q, v):
        return np.full(N, self.c)

    def gravity(self, q):
        return np.full(N, self.c)

    def aba(self, q, v, tau):
        return (tau - self.c) / self.m


def gains(C1=10.0, C2=2.0, alpha=0.5, L=(3.0, 5.0, 0.3, 2.0), lsmc_C1=10.0):
    v = lambda x: np.full(N, float(x))  # noqa: E731
    return GainSet("t", {"sto": StoGains(**{f"L{i + 1}": v(x) for i, x in enumerate(L)}),
                         "ftsmc": FtsmcGains(C1=v(C1), C2=v(C2), alpha=alpha), "lsmc": LsmcGains(C1=v(lsmc_C1)),
                         "pd": PdGains(Kp=v(100.0), Kd=v(10.0)), "ctc": CtcGains(Kp=v(400.0), Kd=v(40.0))})


def controller(law, lam=0.0, limit=1000.0, source="drive", **kw):
    c = Controller(LinearModel(), law, gains(**kw), 0.01, np.full(N, limit), source, lam)
    c.reset(np.zeros(N))
    return c


def step(c, q=0.0, v=0.0, qr=0.04, vr=0.5, ar=1.0):
    f = lambda x: np.full(N, float(x))  # noqa: E731
    return c.step(f(q), f(v), f(qr), f(vr), f(ar)).copy()


def test_sign_and_sig_at_zero_and_away():
    assert K.sign(0.0) == 0.0 and K.sign(-3.0) == -1.0 and K.sign(2.0) == 1.0
    assert K.sig(0.0, 2 / 3) == 0.0 and K.sig(-0.0, 0.5) == 0.0
    assert K.sig(-8.0, 1 / 3) == pytest.approx(-2.0)
    assert K.sig(4.0, 0.5) == pytest.approx(2.0)


def test_ftsmc_torque_eq24_by_hand():
    # h = 0.01, C1 = 10, C2 = 2, α = ½, e1 = 0.04, e2 = 0.5, ẍr = 1, z3 = 0, M = 2, nle = 3
    c = controller("sto-ftsmc")
    tau = step(c)
    u = (1.1 * 0.5 + 10 * 0.04 + 2 * math.sqrt(0.04 + 0.01 * 0.5)) / 0.01 + 1.0
    assert tau == pytest.approx(np.full(N, 2 * u + 3), rel=1e-12)
    # eq. 21: s = e2 + C1 e1 + C2 sig^α(e1) = 0.5 + 0.4 + 2·0.2
    assert c.out.s == pytest.approx(np.full(N, 1.3), rel=1e-12)
    assert c.out.e1 == pytest.approx(np.full(N, 0.04)) and c.out.e2 == pytest.approx(np.full(N, 0.5))


def test_relaxation_zero_is_the_paper_and_lambda_subtracts_lambda_s_over_h():
    paper = step(controller("sto-ftsmc"))
    assert np.array_equal(step(controller("sto-ftsmc", lam=0.0)), paper)
    relaxed = step(controller("sto-ftsmc", lam=0.5))
    # s(k+1) = λ s(k): u loses λ s / h = 0.5 · 1.3 / 0.01, times M = 2
    assert relaxed == pytest.approx(paper - 2 * 0.5 * 1.3 / 0.01, rel=1e-12)


def test_lsmc_torque_eq34_by_hand():
    tau = step(controller("sto-lsmc", lsmc_C1=20.0))
    u = (1.2 * 0.5 + 20 * 0.04) / 0.01 + 1.0
    assert tau == pytest.approx(np.full(N, 2 * u + 3), rel=1e-12)


def test_baselines_by_hand():
    # PD + g: Kp e1 + Kd e2 + g = 100·0.04 + 10·0.5 + 3
    assert step(controller("pd-gravity")) == pytest.approx(np.full(N, 12.0))
    # computed torque: M (ẍr + Kd e2 + Kp e1) + nle = 2 (1 + 40·0.5 + 400·0.04) + 3
    assert step(controller("computed-torque")) == pytest.approx(np.full(N, 2 * 37.0 + 3))


def test_saturation_clips_flags_and_feeds_the_observer_the_applied_torque():
    c = controller("sto-ftsmc", limit=50.0)
    tau = step(c)
    assert np.all(tau == 50.0) and c.out.saturated == 0b111111
    assert c.out.tau_cmd[0] > 50.0
    # eq. 12 with τ = 50 (applied), not τ_cmd: drift = (50 − 3)/2; x̃2 = 0 − 0 → z2 = h·drift
    assert c.z2 == pytest.approx(np.full(N, 0.01 * 47 / 2), rel=1e-12)
    neg = controller("sto-ftsmc", limit=50.0)
    assert np.all(step(neg, qr=-0.04, vr=-0.5, ar=-1.0) == -50.0)


def test_saturation_lets_nan_through_for_the_fault_check():
    b = np.zeros((K.ROWS, N))
    b[K.LIMIT] = 1.0
    b[K.TAU_CMD] = np.nan
    K.saturate(b)
    assert np.all(np.isnan(b[K.TAU]))


def test_sto_update_eq12_by_hand():
    b, g = np.zeros((K.ROWS, N)), np.zeros((K.GROWS, N))
    h = 0.01
    g[K.HL1], g[K.HL2], g[K.L3], g[K.L4] = h * 3.0, h * 5.0, 0.3, 2.0
    b[K.X2] = 0.04
    K.sto_update(b, g, np.full(N, 1.5), h)
    # z2⁺ = h(1.5 + 0) + h·3·sqrt(0.04) + 0.3·0.04 ; z3⁺ = h·5·sign(0.04) + 2·0.04
    assert b[K.ZS2] == pytest.approx(np.full(N, 0.015 + 0.006 + 0.012), rel=1e-12)
    assert b[K.ZS3] == pytest.approx(np.full(N, 0.05 + 0.08), rel=1e-12)
    b[K.X2] = b[K.ZS2]  # x̃2 = 0: sign(0) = 0, only the drift term moves z2
    z2, z3 = b[K.ZS2].copy(), b[K.ZS3].copy()
    K.sto_update(b, g, np.zeros(N), h)
    assert b[K.ZS3] == pytest.approx(z3) and b[K.ZS2] == pytest.approx(z2 + h * z3)


def test_sto_converges_to_a_constant_disturbance():
    """Plant x2⁺ = x2 + h(τ/m − c/m + d) (eq. 5) with constant d; z3 → d (Theorem 1)."""
    h, d = 0.001, np.array([0.5, -2.0, 3.0, 0.0, 10.0, -7.0])
    g = np.zeros((K.GROWS, N))
    g[K.HL1], g[K.HL2], g[K.L3], g[K.L4] = h * 30.0, h * 440.0, 0.3, 30.0
    b = np.zeros((K.ROWS, N))
    x2 = np.zeros(N)
    drift = np.full(N, 0.7)  # f + M⁻¹τ, known to the observer
    tail = []
    for k in range(4000):
        b[K.X2] = x2
        K.sto_update(b, g, drift, h)
        x2 = x2 + h * (drift + d)
        if k >= 3000:
            tail.append(b[K.ZS3].copy())
    tail = np.array(tail)
    # The discrete sign term keeps z3 in a limit cycle of amplitude ≈ h·L2 = 0.44 about d
    # (plus L4·|x̃2|, a few per cent of it).
    assert np.max(np.abs(tail - d)) <= 1.05 * h * 440.0
    assert np.abs(tail.mean(axis=0) - d) == pytest.approx(np.zeros(N), abs=0.01)
    assert np.max(np.abs(b[K.ZS2] - x2)) < 1e-3


def test_dem_is_the_previous_ticks_disturbance_eq32():
    """On the exact Euler model (eq. 5, 7) the DEM recovers d(k−1) to rounding."""
    m, c, h, d = 2.0, 3.0, 0.01, 0.8
    ctl = Controller(LinearModel(m, c), "dem-ftsmc", gains(), h, np.full(N, 1e6), "drive", 0.0)
    q, v = np.zeros(N), np.zeros(N)
    ctl.reset(q)
    z3s = []
    for k in range(5):
        t = k * h
        qr, vr, ar = np.full(N, 0.1 * t**2), np.full(N, 0.2 * t), np.full(N, 0.2)
        tau = ctl.step(q, v, qr, vr, ar).copy()
        z3s.append(ctl.out.z3[0])
        a = (tau - c) / m + d
        q, v = q + h * v, v + h * a
    assert z3s[0] == 0.0  # no past tick at k = 0
    assert z3s[1:] == pytest.approx([d] * 4, rel=1e-9)


def test_difference_velocity_source():
    c = controller("sto-ftsmc", source="difference")
    step(c, q=0.0)
    assert np.all(c.out.v == 0.0)  # k = 0: at rest
    step(c, q=0.002)
    assert c.out.v == pytest.approx(np.full(N, 0.2))  # (0.002 − 0) / 0.01


def test_observer_velocity_source_uses_z2_and_is_refused_without_an_sto():
    c = controller("sto-lsmc", source="observer")
    step(c)
    z2 = c.z2.copy()
    step(c, q=0.001)
    assert np.array_equal(c.out.v, z2)
    from stoftsmc_base.errors import ConfigError

    with pytest.raises(ConfigError, match="velocity_source"):
        controller("dem-ftsmc", source="observer")
