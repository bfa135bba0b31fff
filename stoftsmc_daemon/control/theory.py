"""Gain theory of the paper as pure functions: Theorem 1, Lemma 1/2, eq. 29 and eq. 35.

Everything here is offline arithmetic on the configured gains (no I/O, no clock);
``stoftsmc check-config`` prints it.

Structure used throughout: the gains are per-joint diagonals, so the observer error
system eq. 13 decouples into ``n`` independent 2×2 blocks (one per joint, state
``[x̃2_i, x̃3_i]``). ``A`` of eq. 13 is, up to a permutation, ``blockdiag(A_1..A_n)``
with ``A_i = [[1 − L3_i, h], [−L4_i, 1]]``; every matrix of Theorem 1 (P, Q, Λ1..Λ3)
is chosen block-diagonal too, so inequality (14) holds iff it holds block by block
and all eigenvalue quantities are max/min over the blocks.

Two versions of Theorem 1's bound η1 are computed:

* per joint (``n = 1`` in β1, β2): Theorem 1 applied to joint i's own 2×2 subsystem
  (valid because eq. 12 is elementwise and ``|δ_i| ≤ ‖δ‖ ≤ β``). It bounds
  ``‖[x̃2_i, x̃3_i]‖`` and is what eq. 29 / eq. 35 use per joint (tighter, still rigorous).
* paper-literal (``n = 6``): the theorem's statement for the whole 2n-vector, with
  one common ρ and common scalar multipliers for all blocks.

Scale invariance (why the search normalises freely): replacing
``(P, Λ1, Λ2, Λ3, Q)`` by ``(cP, Λ1/c, Λ2/c, cΛ3, cQ)`` multiplies the left side of
(14) and every β by c, so η1 is unchanged. The search therefore fixes the shape of
P through a discrete Lyapunov equation and optimises only the remaining ratios.

Interpretation choices (the paper is terse; each is stated where used):

* ``|λmax(A)|`` is read as the spectral radius (A is not symmetric).
* β5 uses ``β3·β²`` as in the proof (eq. 17); the theorem statement prints
  ``β3·β2²``, which is dimensionally inconsistent with (17) and taken as a typo.
* ``β = h·d1*`` (Remark 1), ``d1*`` a bound on ``‖ḋ‖`` in rad/s³ supplied by the user.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..extras import need


def _scipy(sub: str) -> Any:
    """scipy is the ``[theory]`` extra: imported when a theory check runs, not with this module."""
    return need(f"scipy.{sub}", "the gain theory (check-config, tune)")


if TYPE_CHECKING:
    from .laws.gains import GainSet

# Default d1* (bound on ‖ḋ‖ of Assumption 1) for check-config, rad/s³. The paper gives no
# value; 100 rad/s³ is a payload-step-free, moderate-speed UR5 guess. Only β = h·d1* uses it.
DEFAULT_D1 = 100.0


# --------------------------------------------------------------------------- eq. 13 / spectral condition


def observer_error_matrix(L3: float, L4: float, h: float) -> np.ndarray:
    """Per-joint 2×2 block of ``A`` in eq. 13: ``[[1 − L3, h], [−L4, 1]]``.

    From eq. 5 and eq. 12: ``x̃2⁺ = (1 − L3)x̃2 + h x̃3 − hL1 sig^½(x̃2)`` and
    ``x̃3⁺ = −L4 x̃2 + x̃3 − hL2 sign(x̃2) + δ``; the nonlinear terms are ``B`` and ``Δ``.
    """
    return np.array([[1.0 - L3, h], [-L4, 1.0]], dtype=np.float64)


def observer_error_blocks(L3: np.ndarray, L4: np.ndarray, h: float) -> np.ndarray:
    """All joints' blocks of eq. 13, shape ``(n, 2, 2)``."""
    L3 = np.asarray(L3, dtype=np.float64)
    L4 = np.asarray(L4, dtype=np.float64)
    return np.stack([observer_error_matrix(a, b, h) for a, b in zip(L3, L4)])


def block_eigenvalues(L3: float, L4: float, h: float) -> np.ndarray:
    """Eigenvalues of one block from its characteristic polynomial.

    ``(1 − L3 − λ)(1 − λ) + h L4 = λ² − (2 − L3)λ + (1 − L3 + h L4) = 0`` — the closed
    form, so the numeric ``eigvals`` can be checked against it.
    """
    return np.roots([1.0, -(2.0 - L3), 1.0 - L3 + h * L4])


def spectral_radius(A: np.ndarray) -> float:
    """``max |λ(A)|`` — the paper's ``|λmax(A)|`` (A is not symmetric, so this reading)."""
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def rho_upper(radius: float) -> float:
    """Largest admissible ρ of Theorem 1: ``|λmax(A)|/sqrt(1 − ρ) < 1 ⇔ ρ < 1 − |λmax|²``.

    Clipped to the theorem's ``0 < ρ < 1``; ``<= 0`` means no ρ works (A not Schur).
    """
    return min(1.0, 1.0 - radius * radius)


# --------------------------------------------------------------------------- inequality (14)


def ineq14_lhs(A: np.ndarray, P: np.ndarray, Lam1: np.ndarray, Lam2: np.ndarray,
               Q: np.ndarray, rho: float) -> np.ndarray:
    """Left side of (14): ``Aᵀ(P + P(Λ1 + Λ2)P)A − (1 − ρ)P + Q`` (must be ``≤ 0``)."""
    M: NDArray[np.float64] = A.T @ (P + P @ (Lam1 + Lam2) @ P) @ A - (1.0 - rho) * P + Q
    return 0.5 * (M + M.T)  # symmetrise away round-off before taking eigenvalues


def ineq14_max_eig(A: np.ndarray, P: np.ndarray, Lam1: np.ndarray, Lam2: np.ndarray,
                   Q: np.ndarray, rho: float) -> float:
    """Largest eigenvalue of the left side of (14); (14) holds iff this is ``<= 0``."""
    return float(np.max(np.linalg.eigvalsh(ineq14_lhs(A, P, Lam1, Lam2, Q, rho))))


def lyapunov_P(A: np.ndarray, rho: float, Qp: np.ndarray) -> np.ndarray:
    """``P`` solving ``AᵀPA − (1 − ρ)P + Qp = 0`` (the linear part of (14)).

    Divided by ``1 − ρ`` this is the standard discrete Lyapunov equation for
    ``As = A/sqrt(1 − ρ)``; it has a unique ``P > 0`` iff ``As`` is Schur, which is
    exactly Theorem 1's spectral condition. scipy solves ``a X aᴴ − X + q = 0``,
    hence ``a = Asᵀ``.
    """
    As = A / math.sqrt(1.0 - rho)
    P: NDArray[np.float64] = _scipy("linalg").solve_discrete_lyapunov(As.T, Qp / (1.0 - rho))
    return 0.5 * (P + P.T)


# --------------------------------------------------------------------------- Theorem 1 bound


def theorem1_betas(P: np.ndarray, Lam1: np.ndarray, Lam2: np.ndarray, Lam3: np.ndarray,
                   Q: np.ndarray, L1max: float, L2max: float, h: float, d1: float,
                   n: int) -> dict[str, float]:
    """β1..β5 of Theorem 1 for given matrices (``L1max``/``L2max`` = max diagonal gains).

    ``H1 = P + Λ1⁻¹ + Λ3``, ``H2 = P + Λ2⁻¹ + PΛ3⁻¹P``;
    ``β1 = 2 n^{3/2} h² λmax(H1) λmax(L1²)``, ``β2 = 2 n² h² λmax(H1) λmax(L2²)``,
    ``β3 = λmax(H2)``, ``β4 = λmin(Q)``, ``β = h d1*`` and
    ``β5 = β1²/(4β4) + β2 + β3 β²`` (as in the proof, eq. 17).
    """
    H1 = P + np.linalg.inv(Lam1) + Lam3
    H2 = P + np.linalg.inv(Lam2) + P @ np.linalg.inv(Lam3) @ P
    h1 = float(np.max(np.linalg.eigvalsh(0.5 * (H1 + H1.T))))
    beta1 = 2.0 * n ** 1.5 * h * h * h1 * L1max ** 2
    beta2 = 2.0 * n ** 2 * h * h * h1 * L2max ** 2
    beta3 = float(np.max(np.linalg.eigvalsh(0.5 * (H2 + H2.T))))
    beta4 = float(np.min(np.linalg.eigvalsh(Q)))
    beta = h * d1
    beta5 = beta1 ** 2 / (4.0 * beta4) + beta2 + beta3 * beta ** 2
    return {"beta1": beta1, "beta2": beta2, "beta3": beta3, "beta4": beta4, "beta": beta,
            "beta5": beta5}


def theorem1_eta1(beta5: float, lam_min_P: float, rho: float) -> float:
    """Ultimate bound of the STO error, Theorem 1 / eq. 20: ``η1 = sqrt(β5 / (λmin(P) ρ))``."""
    return math.sqrt(beta5 / (lam_min_P * rho))


@dataclass
class Theorem1Result:
    """Outcome of the Theorem 1 search for one set of blocks (one joint, or all joints).

    Matrices are block-diagonal over the blocks (``(2m, 2m)`` for ``m`` blocks); ``Lam1``,
    ``Lam2``, ``Lam3`` and ``Q`` are scalar multiples of the identity (the search's family).
    """

    n: int                       # n used in β1, β2
    radius: float                # max spectral radius over the blocks
    rho_max: float               # sup of admissible ρ (1 − radius²)
    found: bool
    rho: float | None = None
    P: np.ndarray | None = None
    lam1: float | None = None
    lam2: float | None = None
    lam3: float | None = None
    q: float | None = None
    max_eig: float | None = None     # of (14)'s left side, verified ≤ 0 when found
    betas: dict[str, float] = field(default_factory=dict)
    eta1: float | None = None
    note: str = ""

    def P_eig_range(self) -> tuple[float, float] | None:
        if self.P is None:
            return None
        ev = np.linalg.eigvalsh(self.P)
        return float(ev[0]), float(ev[-1])


def _blkdiag(mats: Sequence[np.ndarray]) -> np.ndarray:
    m = len(mats)
    out = np.zeros((2 * m, 2 * m))
    for i, M in enumerate(mats):
        out[2 * i:2 * i + 2, 2 * i:2 * i + 2] = M
    return out


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x)) if x > -700 else 0.0


# Margin kept from the largest q that (14) allows, so the verified max eigenvalue is
# strictly negative (not a round-off zero).
_Q_MARGIN = 1e-3


def _sym2_eig(a: float, b: float, c: float) -> tuple[float, float]:
    """Eigenvalues (min, max) of the symmetric 2×2 ``[[a, b], [b, c]]`` — closed form, for speed."""
    m = 0.5 * (a + c)
    r = math.hypot(0.5 * (a - c), b)
    return m - r, m + r


def _evaluate(theta: np.ndarray | Sequence[float], blocks: Sequence[np.ndarray], L1max: float, L2max: float,
              h: float, d1: float, n: int, rho_max: float,
              want_matrices: bool = False) -> tuple[float, dict[str, Any] | None] | None:
    """η1 for one point of the search box; ``None`` if the point is infeasible.

    ``theta = (ρ logit, log w, t logit, s logit, log μ)``:
    ρ = rho_max·σ(θ0); P from the Lyapunov equation with ``Qp = diag(1, w)`` per block
    (x̃2 and x̃3 have different units, so their weights must be free); then
    ``Λ1 + Λ2 = λΣ I`` with λΣ = t·(largest value keeping (14) feasible), split
    ``Λ1 = s λΣ I``, ``Λ2 = (1 − s) λΣ I``; ``Q = q I`` with q just below the largest
    value (14) then admits; ``Λ3 = μ I``.

    With the multipliers scalar, (14) per block reads ``λΣ·AᵀP²A + qI ≤ Qp`` and the
    eigenvalues of H1, H2 follow from those of P, so everything is 2×2 closed form
    here (the search calls this thousands of times); the winner is re-verified on the
    full matrices by :func:`search_theorem1`.
    """
    rho = rho_max * _sigmoid(theta[0])
    if not (0.0 < rho < rho_max):
        return None
    w = math.exp(theta[1])
    if not (0.0 < w < math.inf):
        return None
    Qp = np.diag([1.0, w])
    Ps, Gs = [], []
    lam_cap = math.inf
    pmin, pmax = math.inf, 0.0
    for A in blocks:
        P = lyapunov_P(A, rho, Qp)
        if not np.all(np.isfinite(P)):
            return None
        lo, hi = _sym2_eig(P[0, 0], P[0, 1], P[1, 1])
        if lo <= 0.0:
            return None
        pmin, pmax = min(pmin, lo), max(pmax, hi)
        G = A.T @ P @ P @ A                       # Λ = λI ⇒ AᵀPΛPA = λ·AᵀP²A
        g11, g12, g22 = G[0, 0], 0.5 * (G[0, 1] + G[1, 0]), G[1, 1]
        # largest generalized eigenvalue of (G, Qp): det(G − λ Qp) = 0
        qa, qb, qc = w, -(g11 * w + g22), g11 * g22 - g12 * g12
        disc = max(qb * qb - 4.0 * qa * qc, 0.0)
        lam_cap = min(lam_cap, 1.0 / ((-qb + math.sqrt(disc)) / (2.0 * qa)))
        Ps.append(P)
        Gs.append((g11, g12, g22))
    lam_sum = lam_cap * _sigmoid(theta[2])
    q = min(_sym2_eig(1.0 - lam_sum * g11, -lam_sum * g12, w - lam_sum * g22)[0]
            for g11, g12, g22 in Gs)
    q *= 1.0 - _Q_MARGIN
    if not (q > 0.0 and lam_sum > 0.0):
        return None
    s = _sigmoid(theta[3])
    lam1, lam2 = s * lam_sum, (1.0 - s) * lam_sum
    mu = math.exp(theta[4])
    if lam1 <= 0.0 or lam2 <= 0.0 or not (0.0 < mu < math.inf):
        return None
    h1 = pmax + 1.0 / lam1 + mu                  # λmax(H1), H1 = P + Λ1⁻¹ + Λ3
    beta1 = 2.0 * n ** 1.5 * h * h * h1 * L1max ** 2
    beta2 = 2.0 * n ** 2 * h * h * h1 * L2max ** 2
    beta3 = pmax + pmax * pmax / mu + 1.0 / lam2  # λmax(H2), H2 = P + Λ2⁻¹ + PΛ3⁻¹P
    beta = h * d1
    beta5 = beta1 ** 2 / (4.0 * q) + beta2 + beta3 * beta ** 2
    eta1 = theorem1_eta1(beta5, pmin, rho)
    if not want_matrices:
        return eta1, None
    return eta1, dict(rho=rho, P=_blkdiag(Ps), lam1=lam1, lam2=lam2, lam3=mu, q=q)


# search_theorem1 is pure and costs ~1 s; memoised on its inputs so repeated reports of the
# same gains (several gain sets sharing observer gains, test suites) do not redo it.
_SEARCH_CACHE: dict[tuple[Any, ...], Theorem1Result] = {}


def search_theorem1(blocks: np.ndarray, L1: np.ndarray, L2: np.ndarray, h: float, d1: float,
                    n: int) -> Theorem1Result:
    """Memoised :func:`_search_theorem1` (returns a copy; see there)."""
    blocks = np.asarray(blocks, dtype=np.float64)
    key = (blocks.tobytes(), blocks.shape, float(np.max(L1)), float(np.max(L2)), float(h), float(d1), int(n))
    if key not in _SEARCH_CACHE:
        _SEARCH_CACHE[key] = _search_theorem1(blocks, L1, L2, h, d1, n)
    return copy.deepcopy(_SEARCH_CACHE[key])


def _search_theorem1(blocks: np.ndarray, L1: np.ndarray, L2: np.ndarray, h: float, d1: float,
                     n: int) -> Theorem1Result:
    """Find ρ, P, Λ1, Λ2, Λ3, Q satisfying (14) that make η1 (Theorem 1) smallest.

    Search family (a restriction, so "not found" does not prove infeasibility): per
    block ``P`` solves ``AᵀPA − (1 − ρ)P + diag(1, w) = 0``; ``Λ1 = λ1 I``, ``Λ2 = λ2 I``,
    ``Λ3 = μ I``, ``Q = q I``. Nelder–Mead over (ρ, w, λ1 + λ2, λ1 : λ2, μ) from a grid of
    starts. The winner is then re-verified: the largest eigenvalue of (14)'s full left
    side, computed directly, must be ``<= 0``.
    """
    blocks = np.asarray(blocks, dtype=np.float64)
    radius = max(spectral_radius(A) for A in blocks)
    rmax = rho_upper(radius)
    res = Theorem1Result(n=n, radius=radius, rho_max=rmax, found=False)
    if rmax <= 0.0:
        res.note = f"spectral condition fails: max |λ(A)| = {radius:.6g} >= 1, no ρ in (0, 1) admissible"
        return res
    L1max = float(np.max(L1))
    L2max = float(np.max(L2))
    # identical joints give identical blocks: search over the distinct ones only
    uniq: list[np.ndarray] = []
    blocks_index: list[int] = []
    for A in blocks:
        for j, U in enumerate(uniq):
            if np.array_equal(A, U):
                blocks_index.append(j)
                break
        else:
            blocks_index.append(len(uniq))
            uniq.append(A)

    def cost(theta: np.ndarray) -> float:
        try:
            out = _evaluate(theta, uniq, L1max, L2max, h, d1, n, rmax)
        except (np.linalg.LinAlgError, ValueError, OverflowError, ZeroDivisionError):
            return 1e300
        return 1e300 if out is None or not math.isfinite(out[0]) else out[0]

    best = None
    # starts: ρ at 12 / 50 / 88 % of its range; w and μ span the x̃2 / x̃3 unit mismatch
    for x0 in ([-2.0, -8.0, 0.0, 0.0, -6.0], [0.0, -4.0, 0.0, 0.0, -3.0],
               [2.0, 0.0, 0.0, 0.0, 0.0], [-2.0, -10.0, 2.0, 2.0, -8.0]):
        opt = _scipy("optimize").minimize(cost, np.array(x0), method="Nelder-Mead",
                       options={"maxiter": 1200, "xatol": 1e-5, "fatol": 1e-10})
        if best is None or opt.fun < best.fun:
            best = opt
    if best is None or best.fun >= 1e300:
        res.note = "no feasible point in the search box"
        return res
    evaluated = _evaluate(best.x, uniq, L1max, L2max, h, d1, n, rmax, want_matrices=True)
    assert evaluated is not None and evaluated[1] is not None  # best.fun < 1e300: a feasible point
    info = evaluated[1]
    # Verify on the full block-diagonal matrices, independently of the search's 2×2
    # shortcuts: (14)'s largest eigenvalue directly, and η1 from the general β formulas.
    P_full = _blkdiag([info["P"][2 * blocks_index[i]:2 * blocks_index[i] + 2,
                                 2 * blocks_index[i]:2 * blocks_index[i] + 2]
                       for i in range(len(blocks))])
    eye = np.eye(P_full.shape[0])
    A_full = _blkdiag(list(blocks))
    max_eig = ineq14_max_eig(A_full, P_full, info["lam1"] * eye, info["lam2"] * eye,
                             info["q"] * eye, info["rho"])
    betas = theorem1_betas(P_full, info["lam1"] * eye, info["lam2"] * eye, info["lam3"] * eye,
                           info["q"] * eye, L1max, L2max, h, d1, n)
    res.rho, res.P = info["rho"], P_full
    res.lam1, res.lam2, res.lam3, res.q = info["lam1"], info["lam2"], info["lam3"], info["q"]
    res.betas, res.max_eig = betas, max_eig
    res.eta1 = theorem1_eta1(betas["beta5"], float(np.linalg.eigvalsh(P_full)[0]), info["rho"])
    res.found = max_eig <= 0.0
    if not res.found:
        res.note = f"best point violates (14): max eigenvalue {max_eig:.3g} > 0"
        res.eta1 = None
    return res


# --------------------------------------------------------------------------- Lemma 1, 2; eq. 29, 35


def phi(alpha: float) -> float:
    """Φ(α) of Lemma 1, eq. 10: ``1 + α^{α/(1−α)} − α^{1/(1−α)}`` (Φ(2/3) = 1 + 4/9 − 8/27)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"Lemma 1 needs 0 < alpha < 1, got {alpha!r}")
    return float(1.0 + alpha ** (alpha / (1.0 - alpha)) - alpha ** (1.0 / (1.0 - alpha)))


def lemma1_bound(iota1: ArrayLike, iota2: ArrayLike, nu: float | np.ndarray, alpha: float) -> np.ndarray:
    """Ultimate bound of ``ξ⁺ = ξ − ι1 sig^α ξ − ι2 ξ + χ``, ``|χ| ≤ ν`` (Lemma 1, eq. 9).

    ``Φ(α)·max{(ν/ι1)^{1/α}, (ι1/(1 − ι2))^{1/(1−α)}}``; needs ι1 > 0, 0 < ι2 < 1.
    Works elementwise on arrays.
    """
    i1 = np.asarray(iota1, dtype=np.float64)
    i2 = np.asarray(iota2, dtype=np.float64)
    out: np.ndarray = phi(alpha) * np.maximum((nu / i1) ** (1.0 / alpha),
                                              (i1 / (1.0 - i2)) ** (1.0 / (1.0 - alpha)))
    return out


def lemma2_bound(iota: ArrayLike, nu: float | np.ndarray) -> np.ndarray:
    """Ultimate bound ``ν/|ι|`` of ``ξ⁺ = ξ − ιξ + χ``, ``|ι| < 1``, ``|χ| < ν`` (Lemma 2)."""
    out: np.ndarray = nu / np.abs(np.asarray(iota, dtype=np.float64))
    return out


def ftsmc_bound(h: float, eta1: ArrayLike, c1: ArrayLike, c2: ArrayLike, alpha: float) -> np.ndarray:
    """FTSMC ultimate position-error bound ρ1 per joint, eq. 29 (rad).

    eq. 27 is Lemma 1's system with ``ι1 = h c2i``, ``ι2 = h c1i``, ``χ = h s(k)`` and
    ``|s| ≤ h η1`` (eq. 26), so ``ν = h² η1``:
    ``ρ1 = Φ(α) max{(h η1/c2i)^{1/α}, (h c2i/(1 − h c1i))^{1/(1−α)}}``.
    """
    c1a = np.asarray(c1, dtype=np.float64)
    c2a = np.asarray(c2, dtype=np.float64)
    return lemma1_bound(h * c2a, h * c1a, h * h * np.asarray(eta1, dtype=np.float64), alpha)


def ftsmc_bound_terms(h: float, eta1: ArrayLike, c1: ArrayLike, c2: ArrayLike,
                      alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """The two terms inside eq. 29's max (without Φ): disturbance term and surface term."""
    c1a = np.asarray(c1, dtype=np.float64)
    c2a = np.asarray(c2, dtype=np.float64)
    t1 = (h * np.asarray(eta1, dtype=np.float64) / c2a) ** (1.0 / alpha)
    t2 = (h * c2a / (1.0 - h * c1a)) ** (1.0 / (1.0 - alpha))
    return t1, t2


def lsmc_bound(h: float, eta1: ArrayLike, c1: ArrayLike) -> np.ndarray:
    """LSMC ultimate position-error bound per joint, eq. 35: ``h η1 / c1i`` (rad).

    Lemma 2 with ``ι = h c1i`` and ``ν = h·(h η1)``.
    """
    return lemma2_bound(h * np.asarray(c1, dtype=np.float64), h * h * np.asarray(eta1, dtype=np.float64))


# --------------------------------------------------------------------------- one gain set


def _result_dict(r: Theorem1Result) -> dict[str, Any]:
    rng = r.P_eig_range()
    return {
        "n": r.n, "found": r.found, "rho": r.rho, "rho_max": r.rho_max,
        "P_eig_min": rng[0] if rng else None, "P_eig_max": rng[1] if rng else None,
        "P": r.P.tolist() if r.P is not None and r.P.shape[0] <= 2 else None,
        "Lambda1": r.lam1, "Lambda2": r.lam2, "Lambda3": r.lam3, "Q": r.q,
        "ineq14_max_eig": r.max_eig, "betas": r.betas, "eta1": r.eta1, "note": r.note,
    }


def analyze_gain_set(gs: GainSet, h: float, d1: float = DEFAULT_D1,
                     joint_range: ArrayLike | None = None) -> dict[str, Any]:
    """All theory results for one :class:`~stoftsmc_daemon.config.GainSet`, JSON-ready.

    ``joint_range`` (rad, per joint) marks a position bound as vacuous when it is not
    smaller than the joint's travel. Identical joints are searched once (cached).
    """
    L1, L2, L3, L4 = (np.asarray(x, dtype=np.float64) for x in (gs.sto.L1, gs.sto.L2, gs.sto.L3, gs.sto.L4))
    c1f, c2f = np.asarray(gs.ftsmc.C1, float), np.asarray(gs.ftsmc.C2, float)
    c1l = np.asarray(gs.lsmc.C1, float)
    alpha = float(gs.ftsmc.alpha)
    n = len(c1f)
    blocks = observer_error_blocks(L3, L4, h)

    out: dict[str, Any] = {"name": gs.name, "h": h, "d1": d1, "beta": h * d1}
    # 1. conditions below eq. 21 / 33 and α (eq. 30)
    out["hC1_ftsmc"] = (h * c1f).tolist()
    out["hC1_lsmc"] = (h * c1l).tolist()
    out["hC1_ok"] = bool(np.all((h * c1f > 0) & (h * c1f < 1)) and np.all((h * c1l > 0) & (h * c1l < 1)))
    out["alpha"] = alpha
    out["alpha_ok"] = 0.0 < alpha < 1.0
    out["alpha_is_two_thirds"] = abs(alpha - 2.0 / 3.0) < 1e-9

    # 2. spectral condition per joint
    eig = [np.linalg.eigvals(A) for A in blocks]
    radii = [float(np.max(np.abs(e))) for e in eig]
    out["spectral"] = {
        "eigenvalues": [[[float(z.real), float(z.imag)] for z in e] for e in eig],
        "radius": radii,
        "rho_max": [rho_upper(r) for r in radii],
        "ok": bool(all(r < 1.0 for r in radii)),
    }

    # 3./4. Theorem 1 per joint (n = 1), cached on identical gains
    cache: dict[tuple[float, float, float, float], Theorem1Result] = {}
    per_joint = []
    for i in range(n):
        key = (L1[i], L2[i], L3[i], L4[i])
        if key not in cache:
            cache[key] = search_theorem1(blocks[i:i + 1], L1[i:i + 1], L2[i:i + 1], h, d1, n=1)
        per_joint.append(cache[key])
    out["theorem1_joint"] = [_result_dict(r) for r in per_joint]
    # paper-literal: n = 6, all blocks at once with common ρ and multipliers
    lit = search_theorem1(blocks, L1, L2, h, d1, n=n)
    out["theorem1_paper"] = _result_dict(lit)

    out["phi"] = phi(alpha) if 0 < alpha < 1 else None
    eta_j = np.array([r.eta1 if r.eta1 is not None else np.nan for r in per_joint])
    out["eta1_joint"] = eta_j.tolist()
    out["eta1_paper"] = lit.eta1
    out["s_bound_joint"] = (h * eta_j).tolist()  # eq. 26

    def bounds(eta: ArrayLike | None) -> dict[str, Any] | None:
        if eta is None or not np.all(np.isfinite(eta)) or not (0 < alpha < 1):
            return None
        t1, t2 = ftsmc_bound_terms(h, eta, c1f, c2f, alpha)
        b29 = ftsmc_bound(h, eta, c1f, c2f, alpha)
        b35 = lsmc_bound(h, eta, c1l) * np.ones(n)
        d = {"eq29_rad": np.broadcast_to(b29, (n,)).tolist(),
             "eq29_deg": np.degrees(np.broadcast_to(b29, (n,))).tolist(),
             "eq29_term_disturbance": np.broadcast_to(t1, (n,)).tolist(),
             "eq29_term_surface": np.broadcast_to(t2, (n,)).tolist(),
             "eq35_rad": b35.tolist(), "eq35_deg": np.degrees(b35).tolist()}
        if joint_range is not None:
            jr = np.asarray(joint_range, float)
            d["eq29_vacuous"] = (np.broadcast_to(b29, (n,)) >= jr).tolist()
            d["eq35_vacuous"] = (b35 >= jr).tolist()
        return d

    out["bounds_joint"] = bounds(eta_j)
    out["bounds_paper"] = bounds(lit.eta1)
    out["joint_range"] = None if joint_range is None else np.asarray(joint_range, float).tolist()
    return out
