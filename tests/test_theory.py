"""Gain theory (stoftsmc_daemon.control.theory) against hand-derived values.

Every expected number below is worked out in the comment next to it, not taken
from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from stoftsmc_daemon.control import theory as T

H = 1e-3


# --------------------------------------------------------------------------- eq. 13 block, spectral condition


def test_block_matrix_table1():
    # A_i = [[1 - L3, h], [-L4, 1]] with L3 = 0.3, L4 = 30, h = 1e-3
    A = T.observer_error_matrix(0.3, 30.0, H)
    np.testing.assert_array_equal(A, [[0.7, 0.001], [-30.0, 1.0]])


def test_block_eigenvalues_table1_by_hand():
    # (0.7 - λ)(1 - λ) + 0.03 = λ² - 1.7λ + 0.73 = 0
    # discriminant 1.7² - 4·0.73 = 2.89 - 2.92 = -0.03 → λ = 0.85 ± j·sqrt(0.0075)
    # |λ|² = 0.85² + 0.0075 = 0.73 (= constant term) → radius sqrt(0.73); ρ < 1 - 0.73 = 0.27
    hand = np.array([0.85 + 1j * math.sqrt(0.0075), 0.85 - 1j * math.sqrt(0.0075)])
    A = T.observer_error_matrix(0.3, 30.0, H)
    num = np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(num, np.sort_complex(hand), atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(T.block_eigenvalues(0.3, 30.0, H)),
                               np.sort_complex(hand), atol=1e-12)
    r = T.spectral_radius(A)
    assert r == pytest.approx(math.sqrt(0.73), abs=1e-12)
    assert r == pytest.approx(0.8544003745, abs=1e-9)
    assert T.rho_upper(r) == pytest.approx(0.27, abs=1e-12)


def test_block_eigenvalues_real_case_by_hand():
    # L3 = 0.5, L4 = 10: λ² - 1.5λ + (0.5 + 0.01) = 0, disc = 2.25 - 2.04 = 0.21
    # λ = (1.5 ± sqrt(0.21))/2 = 0.97912878..., 0.52087122...
    A = T.observer_error_matrix(0.5, 10.0, H)
    lam = np.sort(np.linalg.eigvals(A).real)
    np.testing.assert_allclose(lam, [(1.5 - math.sqrt(0.21)) / 2, (1.5 + math.sqrt(0.21)) / 2], atol=1e-12)
    r = T.spectral_radius(A)
    assert T.rho_upper(r) == pytest.approx(1 - ((1.5 + math.sqrt(0.21)) / 2) ** 2, abs=1e-12)


def test_unstable_observer_has_no_admissible_rho():
    # L3 = 2.5: λ² + 0.5λ - 1.47 = 0 → λ = (-0.5 - sqrt(6.13))/2 ≈ -1.488, |λ| > 1
    A = T.observer_error_matrix(2.5, 30.0, H)
    r = T.spectral_radius(A)
    assert r == pytest.approx((0.5 + math.sqrt(0.25 + 4 * 1.47)) / 2, abs=1e-12)
    assert T.rho_upper(r) < 0
    res = T.search_theorem1(A[None], np.array([300.0]), np.array([4.4e4]), H, 100.0, n=1)
    assert not res.found
    assert res.eta1 is None
    assert "spectral condition fails" in res.note


def test_blocks_stack_per_joint():
    blocks = T.observer_error_blocks(np.array([0.3, 0.5]), np.array([30.0, 10.0]), H)
    assert blocks.shape == (2, 2, 2)
    np.testing.assert_array_equal(blocks[1], [[0.5, 0.001], [-10.0, 1.0]])


# --------------------------------------------------------------------------- (14), Lyapunov, η1


def test_lyapunov_P_solves_linear_part_of_14():
    A = T.observer_error_matrix(0.3, 30.0, H)
    rho, Qp = 0.1, np.diag([1.0, 1e-3])
    P = T.lyapunov_P(A, rho, Qp)
    np.testing.assert_allclose(A.T @ P @ A - (1 - rho) * P + Qp, 0.0, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(P) > 0)


def test_ineq14_lhs_scalar_case_by_hand():
    # 1×1 "matrices": a²(p + p(λ1+λ2)p) - (1-ρ)p + q with a = 0.5, p = 2, λ1 = λ2 = 0.1, ρ = 0.2, q = 0.3
    # = 0.25·(2 + 2·0.2·2) - 0.8·2 + 0.3 = 0.25·2.8 - 1.6 + 0.3 = -0.6
    m = lambda x: np.array([[x]])  # noqa: E731
    assert T.ineq14_max_eig(m(0.5), m(2.0), m(0.1), m(0.1), m(0.3), 0.2) == pytest.approx(-0.6)


def test_betas_scalar_case_by_hand():
    # n = 1, P = 2, Λ1 = 0.5, Λ2 = 0.25, Λ3 = 4, Q = 0.1, L1 = 10, L2 = 20, h = 0.01, d1 = 5
    # H1 = 2 + 2 + 4 = 8; H2 = 2 + 4 + 2·(1/4)·2 = 7
    # β1 = 2·1·1e-4·8·100 = 0.16; β2 = 2·1·1e-4·8·400 = 0.64; β3 = 7; β4 = 0.1; β = 0.05
    # β5 = 0.16²/(0.4) + 0.64 + 7·0.0025 = 0.064 + 0.64 + 0.0175 = 0.7215
    m = lambda x: np.array([[x]])  # noqa: E731
    b = T.theorem1_betas(m(2.0), m(0.5), m(0.25), m(4.0), m(0.1), 10.0, 20.0, 0.01, 5.0, n=1)
    assert b["beta1"] == pytest.approx(0.16)
    assert b["beta2"] == pytest.approx(0.64)
    assert b["beta3"] == pytest.approx(7.0)
    assert b["beta4"] == pytest.approx(0.1)
    assert b["beta5"] == pytest.approx(0.7215)
    # η1 = sqrt(β5/(λmin(P) ρ)) with ρ = 0.5: sqrt(0.7215/1) = 0.84941...
    assert T.theorem1_eta1(b["beta5"], 2.0, 0.5) == pytest.approx(math.sqrt(0.7215))


def test_betas_n_factors():
    # β1 ∝ n^{3/2}, β2 ∝ n²: n = 4 multiplies them by 8 and 16
    m = lambda x: np.array([[x]])  # noqa: E731
    b1 = T.theorem1_betas(m(2.0), m(0.5), m(0.25), m(4.0), m(0.1), 10.0, 20.0, 0.01, 5.0, n=1)
    b4 = T.theorem1_betas(m(2.0), m(0.5), m(0.25), m(4.0), m(0.1), 10.0, 20.0, 0.01, 5.0, n=4)
    assert b4["beta1"] == pytest.approx(8 * b1["beta1"])
    assert b4["beta2"] == pytest.approx(16 * b1["beta2"])


def test_eta1_scale_invariance():
    # (P, Λ1, Λ2, Λ3, Q) → (cP, Λ1/c, Λ2/c, cΛ3, cQ) scales every β by c and λmin(P) by c
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2, 2))
    P = X @ X.T + np.eye(2)
    I = np.eye(2)
    args = (300.0, 4.4e4, H, 100.0, 1)
    b = T.theorem1_betas(P, 0.3 * I, 0.2 * I, 0.7 * I, 0.05 * I, *args)
    c = 37.0
    bc = T.theorem1_betas(c * P, 0.3 / c * I, 0.2 / c * I, 0.7 * c * I, 0.05 * c * I, *args)
    assert bc["beta5"] == pytest.approx(c * b["beta5"], rel=1e-10)
    pmin = np.linalg.eigvalsh(P)[0]
    assert T.theorem1_eta1(bc["beta5"], c * pmin, 0.1) == pytest.approx(T.theorem1_eta1(b["beta5"], pmin, 0.1))


@pytest.fixture(scope="module")
def table1_search():
    A = T.observer_error_matrix(0.3, 30.0, H)
    return A, T.search_theorem1(A[None], np.array([300.0]), np.array([4.4e4]), H, 100.0, n=1)


def test_search_finds_P_for_table1_and_it_verifies(table1_search):
    A, res = table1_search
    assert res.found, res.note
    assert 0 < res.rho < 0.27
    P = res.P
    np.testing.assert_allclose(P, P.T, atol=0)
    assert np.linalg.eigvalsh(P)[0] > 0
    assert res.lam1 > 0 and res.lam2 > 0 and res.lam3 > 0 and res.q > 0
    # recompute (14) here, independently of theory.ineq14_lhs
    Lsum = (res.lam1 + res.lam2) * np.eye(2)
    M = A.T @ (P + P @ Lsum @ P) @ A - (1 - res.rho) * P + res.q * np.eye(2)
    assert np.max(np.linalg.eigvalsh((M + M.T) / 2)) <= 0.0
    assert res.max_eig <= 0.0


def test_search_eta1_matches_theorem1_formula(table1_search):
    # η1 recomputed from the theorem's definitions (n = 1) with the found matrices
    _, res = table1_search
    P, I = res.P, np.eye(2)
    H1 = P + I / res.lam1 + res.lam3 * I
    H2 = P + I / res.lam2 + P @ P / res.lam3
    b1 = 2 * H * H * np.linalg.eigvalsh(H1)[-1] * 300.0 ** 2
    b2 = 2 * H * H * np.linalg.eigvalsh(H1)[-1] * (4.4e4) ** 2
    b3 = np.linalg.eigvalsh(H2)[-1]
    b5 = b1 ** 2 / (4 * res.q) + b2 + b3 * (H * 100.0) ** 2
    eta1 = math.sqrt(b5 / (np.linalg.eigvalsh(P)[0] * res.rho))
    assert res.eta1 == pytest.approx(eta1, rel=1e-9)
    # Honest finding, documented: Theorem 1's bound is huge for Table 1 gains (η1 ≫ 1e4 rad/s²),
    # and it is the observer's own switching terms (β1 ∝ h²L1², β2 ∝ h²L2², h·L2 = 44 rad/s² per
    # tick) that make it so, not the disturbance term β3·β² (β = h·d1*).
    assert b1 ** 2 / (4 * res.q) + b2 > 0.99 * b5
    assert b3 * (H * 100.0) ** 2 < 0.01 * b5
    assert res.eta1 > 1e4


def test_search_is_not_far_from_optimal_on_a_grid(table1_search):
    # a coarse independent grid over ρ and w with the same family must not beat the optimiser
    A, res = table1_search
    best = math.inf
    for rho in np.linspace(0.005, 0.26, 12):
        for w in np.logspace(-6, 0, 7):
            for lw in (0.1, 0.5, 0.9):
                for s in (0.5, 0.99, 0.9999):
                    for mu in np.logspace(-4, 0, 5):
                        out = T._evaluate([math.log(rho / (0.27 - rho)), math.log(w),
                                           math.log(lw / (1 - lw)), math.log(s / (1 - s)), math.log(mu)],
                                          [A], 300.0, 4.4e4, H, 100.0, 1, 0.27)
                        if out is not None:
                            best = min(best, out[0])
    assert res.eta1 <= best * 1.0001


# --------------------------------------------------------------------------- Lemma 1 / 2, eq. 29, eq. 35


def test_phi_two_thirds_by_hand():
    # α = 2/3: α/(1-α) = 2, 1/(1-α) = 3 → Φ = 1 + 4/9 - 8/27 = 31/27 = 1.148148...
    assert T.phi(2.0 / 3.0) == pytest.approx(31.0 / 27.0, abs=1e-12)
    assert T.phi(2.0 / 3.0) == pytest.approx(1.148148148, abs=1e-9)


def test_phi_half_by_hand():
    # α = 1/2: exponents 1 and 2 → 1 + 0.5 - 0.25 = 1.25
    assert T.phi(0.5) == pytest.approx(1.25)


@pytest.mark.parametrize("alpha", [0.0, 1.0, 1.5, -0.1])
def test_phi_rejects_alpha_outside_open_unit_interval(alpha):
    with pytest.raises(ValueError):
        T.phi(alpha)


def test_eq29_disturbance_term_dominates_by_hand():
    # h = 1e-3, η1 = 1000, c1 = 400, c2 = 30, α = 2/3:
    # (hη1/c2)^{3/2} = (1/30)^{1.5} = 1/(30·sqrt(30)) = 6.08581e-3
    # (hc2/(1 - hc1))^3 = (0.03/0.6)^3 = 1.25e-4 → max = 6.08581e-3; × 31/27 = 6.98741e-3 rad
    expect = 31 / 27 / (30 * math.sqrt(30))
    assert T.ftsmc_bound(H, 1000.0, 400.0, 30.0, 2 / 3) == pytest.approx(expect, rel=1e-12)
    assert float(T.ftsmc_bound(H, 1000.0, 400.0, 30.0, 2 / 3)) == pytest.approx(6.98741e-3, rel=1e-5)


def test_eq29_surface_term_dominates_by_hand():
    # η1 = 10: (1/3000)^{1.5} = 6.09e-6 < 1.25e-4 → ρ1 = 31/27 · 1.25e-4 = 1.4351852e-4 rad
    assert T.ftsmc_bound(H, 10.0, 400.0, 30.0, 2 / 3) == pytest.approx(31 / 27 * 1.25e-4, rel=1e-12)
    t1, t2 = T.ftsmc_bound_terms(H, 10.0, 400.0, 30.0, 2 / 3)
    assert t1 == pytest.approx((1 / 3000) ** 1.5)
    assert t2 == pytest.approx(1.25e-4)


def test_eq29_is_lemma1_with_paper_substitution():
    # ι1 = h c2, ι2 = h c1, ν = h²η1 (eq. 27 with |s| ≤ hη1)
    got = T.lemma1_bound(H * 30.0, H * 400.0, H * H * 1000.0, 2 / 3)
    assert got == pytest.approx(T.ftsmc_bound(H, 1000.0, 400.0, 30.0, 2 / 3))


def test_eq35_by_hand():
    # h η1 / c1 = 1e-3 · 1000 / 400 = 2.5e-3 rad; per joint with Table 1's LSMC C1
    assert T.lsmc_bound(H, 1000.0, 400.0) == pytest.approx(2.5e-3)
    np.testing.assert_allclose(T.lsmc_bound(H, 1000.0, np.array([430.0, 320.0, 220.0])),
                               [1 / 430, 1 / 320, 1 / 220], rtol=1e-12)
    # Lemma 2 form: ι = h c1 = 0.4, ν = h·(hη1) = 1e-3 → ν/ι = 2.5e-3
    assert T.lemma2_bound(0.4, 1e-3) == pytest.approx(2.5e-3)


def test_eq29_order_h3_for_fixed_eta1_scaling():
    # with η1 = O(h) (the paper's premise), halving h divides ρ1 by 2³ when α = 2/3
    # (both terms are O(h³) asymptotically; 1 - h c1 → 1 makes the ratio approach 8)
    def rho1(h):
        return float(T.ftsmc_bound(h, 1e3 * h / 1e-3, 400.0, 30.0, 2 / 3))
    ratio = rho1(1e-5) / rho1(0.5e-5)
    assert ratio == pytest.approx(8.0, rel=0.01)
