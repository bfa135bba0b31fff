"""Closed-loop error dynamics of every law with a d-tick actuation delay (linear part, per joint).

A CiA 402 drive in a cyclic synchronous mode applies the setpoint received
after SYNC k at SYNC k+1, so the torque computed at tick k acts over
[k+d, k+d+1] with d = 1 (more with a slower bus). The paper's discrete model
(eq. 5) has d = 0. This module writes each law's closed loop, per joint, as a
linear map ``x(k+1) = A x(k)`` and reports its spectral radius for d = 0, 1, 2.

Model (per joint i, diagonal gains, nominal model: the law's ``M`` and ``f`` are
the plant's, so they cancel; the disturbance ``d`` is constant; the reference is
followed with ``ẍr`` known, so it cancels too). In acceleration units, with
``u(k)`` the law's commanded ``M⁻¹τ + f`` (eq. 24's bracket divided by h)::

    e1(k+1) = e1(k) + h e2(k)                             (eq. 7)
    e2(k+1) = e2(k) − h (u(k − d) + d)                    (eq. 7, delayed input)

Laws (``λ`` = ``controller.relaxation``, ``s(k+1) = λ s(k)`` in place of eq. 22):

* STO-FTSMC (eq. 24) / STO-LSMC (eq. 34):
  ``u = [(1 + h c1) e2 + c1 e1 − λ s]/h − z3``, ``s = e2 + c1 e1`` (eq. 33). The
  FTSMC's ``C2 sig^α`` term has no linearization at e1 = 0 (infinite slope) and is
  dropped: its linear part is LSMC's with FTSMC's C1.
* their STO (eq. 12), linear part as in eq. 13's ``A`` (the switching terms
  ``L1 sig^½``, ``L2 sign`` are eq. 13's ``B``, bounded, left out as Theorem 1 does),
  fed the acceleration ``u_fed(k)``::

      x̃2(k+1) = (1 − L3) x̃2 + h x̃3 + h (u(k − d) − u_fed(k))
      x̃3(k+1) = x̃3 − L4 x̃2,       z3 = d − x̃3

  ``u_fed = u(k)`` is what the paper's laws do (the commanded torque); the
  delay-compensated laws feed ``u(k − d)``, the torque acting (docs/delay-compensation.md).
* STO-FTSMC-DC / STO-LSMC-DC (docs/delay-compensation.md): the same law on the errors
  predicted d ticks ahead, ``ê(j+1) = [ê1 + h ê2, ê2 − h (u(k+j−d) + z3)]``, and the
  STO fed the acting ``u(k − d)``.
* DEM-FTSMC (eq. 32): ``z3(k) = −(e2(k) − e2(k−1))/h − u(k−1)``, i.e.
  ``d − z3 = u(k−1) − u(k−1−d)`` (exact for d = 0); with ``dem.torque: acting`` eq. 32
  subtracts the acting ``u(k−1−d)`` and ``d − z3 = 0``.
* PD + g: ``u = (Kp e1 + Kd e2)/m`` with ``m`` the joint's diagonal inertia at the
  configured initial position (gravity cancels).
* computed torque: ``u = Kp e1 + Kd e2`` (ẍr and nle cancel).

Each law class of the registry carries its loop as :attr:`~.laws.law.Law.linear`
(a :class:`LinearLoop` below: :class:`SlidingLoop` or :class:`GainLoop`); a law
without one (``None``) is reported as not analysed. The matrices are built column
by column from the loop's update rule (the rules are linear), so each law is
written once, as above. Hand-derived checks: for
STO-LSMC with d = 0 the eigenvalues are {λ, 1 − h c1} ∪ eig(eq. 13's A); with
d = 1, λ = 0 and an exact disturbance estimate, ``s(k+1) = s(k) − s(k−1)`` up to
O(h c1): z² − z + 1 = 0, |z| = 1 (marginal); in general z² − z + (1 − λ) = 0.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

DELAYS = (0, 1, 2)
MARGINAL_TOL = 1e-3   # |z| within this of 1 counts as marginal (the ±noise of round-off and O(h) terms)


@dataclass(frozen=True)
class JointLaw:
    """One joint's linear law parameters; unused ones stay 0."""

    h: float
    c1: float = 0.0          # 1/s, sliding-surface gain (eq. 21 / 33)
    lam: float = 0.0         # relaxation λ
    L3: float = 0.0          # STO linear gains (eq. 12)
    L4: float = 0.0
    kp: float = 0.0          # PD: N·m/rad; CTC: 1/s²
    kd: float = 0.0          # PD: N·m·s/rad; CTC: 1/s
    inertia: float = 1.0     # kg·m², PD + g's m
    gain: float = 1.0        # true / modelled acceleration per unit torque (model inertia / true inertia)
    acting: bool = False     # DEM: eq. 32 subtracts the torque that acted (gains dem.torque: acting)


class LinearLoop:
    """A law's linear closed loop per joint: its state names and one tick (module docstring)."""

    observer = False         # states x̃2, x̃3 of the STO (eq. 13)
    extra_history = 0        # inputs kept beyond the d in flight (DEM's u(k − 1 − d))

    def states(self, d: int) -> list[str]:
        names = ["e1", "e2"] + (["x2t", "x3t"] if self.observer else [])
        return names + [f"u{j}" for j in range(1, d + self.extra_history + 1)]   # u_j = u(k − j)

    def joint(self, gains: Any, i: int, h: float, lam: float, inertia: float) -> JointLaw:
        """Joint ``i``'s parameters from a gain set (raises ConfigError when a key is missing)."""
        raise NotImplementedError

    def control(self, p: JointLaw, d: int, x: dict[str, float]) -> float:
        """``u(k)`` from the state ``x`` (by name)."""
        raise NotImplementedError

    def fed(self, u: float, acting: float) -> float:
        """The acceleration the observer is fed: the commanded ``u(k)`` (the paper's laws)."""
        return u

    def step(self, p: JointLaw, d: int, x: dict[str, float]) -> dict[str, float]:
        h, u = p.h, self.control(p, d, x)
        acting = u if d == 0 else x[f"u{d}"]
        out = {"e1": x["e1"] + h * x["e2"], "e2": x["e2"] - h * p.gain * acting}
        if self.observer:
            out["x2t"] = (1.0 - p.L3) * x["x2t"] + h * x["x3t"] + h * (p.gain * acting - self.fed(u, acting))
            out["x3t"] = x["x3t"] - p.L4 * x["x2t"]
        depth = d + self.extra_history
        if depth:
            out["u1"] = u
            for j in range(2, depth + 1):
                out[f"u{j}"] = x[f"u{j - 1}"]
        return out


class SlidingLoop(LinearLoop):
    """Eq. 24 / 34 linearised; ``estimator`` "sto" (eq. 12), "dem" (eq. 32) or "exact" (z3 = d,
    analysis only); ``compensated``: the law on the errors predicted d ticks ahead, the STO fed
    the acting torque (docs/delay-compensation.md)."""

    def __init__(self, c1_key: str, estimator: str = "sto", compensated: bool = False) -> None:
        self.c1_key, self.estimator, self.compensated = c1_key, estimator, compensated
        self.observer = estimator == "sto"
        self.extra_history = 1 if estimator == "dem" else 0

    def joint(self, gains: Any, i: int, h: float, lam: float, inertia: float) -> JointLaw:
        sto = gains.sto if self.observer else None
        dem = gains.sections.get("dem") if self.estimator == "dem" else None
        return JointLaw(h=h, c1=float(getattr(gains, self.c1_key).C1[i]), lam=float(lam),
                        L3=float(sto.L3[i]) if sto else 0.0, L4=float(sto.L4[i]) if sto else 0.0,
                        acting=dem is not None and dem.torque == "acting")

    def control(self, p: JointLaw, d: int, x: dict[str, float]) -> float:
        h, e1, e2 = p.h, x["e1"], x["e2"]
        if self.estimator == "dem":
            # eq. 32's error: the torque it subtracts (u(k−1), or with dem.torque acting the acting
            # u(k−1−d)) less the one that acted
            x3t = (x[f"u{1 + d}"] if p.acting else x["u1"]) - p.gain * x[f"u{1 + d}"]
        elif self.estimator == "exact":
            x3t = 0.0
        else:
            x3t = x["x3t"]
        if self.compensated:
            # predict e1, e2 at k + d with the model, z3 and the inputs in flight (doc eq. P1)
            for j in range(d):
                e1, e2 = e1 + h * e2, e2 - h * (x[f"u{d - j}"] - x3t)
        s = e2 + p.c1 * e1
        return ((1.0 + h * p.c1) * e2 + p.c1 * e1 - p.lam * s) / h + x3t   # − z3, z3 = d − x̃3, d ≡ 0

    def fed(self, u: float, acting: float) -> float:
        return acting if self.compensated else u


class GainLoop(LinearLoop):
    """``u = (Kp e1 + Kd e2) / m``: PD + g (``per_inertia``, m the joint's inertia at q0) or
    computed torque (m = 1: ẍr and nle cancel)."""

    def __init__(self, key: str, per_inertia: bool) -> None:
        self.key, self.per_inertia = key, per_inertia

    def joint(self, gains: Any, i: int, h: float, lam: float, inertia: float) -> JointLaw:
        g = getattr(gains, self.key)
        return JointLaw(h=h, lam=float(lam), kp=float(g.Kp[i]), kd=float(g.Kd[i]),
                        inertia=float(inertia) if self.per_inertia else 1.0)

    def control(self, p: JointLaw, d: int, x: dict[str, float]) -> float:
        return (p.kp * x["e1"] + p.kd * x["e2"]) / p.inertia


EXACT_LSMC = SlidingLoop("lsmc", estimator="exact")   # analysis only: the e2 loop on its own


def loop_of(law: Any) -> LinearLoop | None:
    """A :class:`LinearLoop`, or a law class (its :attr:`linear`), or ``"exact-lsmc"`` → the loop.

    Law names are resolved by the caller through the registry
    (:func:`stoftsmc_daemon.control.laws.linear_loops`): the laws import this module.
    """
    if law is None or isinstance(law, LinearLoop):
        return law
    if law == "exact-lsmc":
        return EXACT_LSMC
    linear: LinearLoop | None = law.linear
    return linear


def closed_loop_matrix(law: Any, p: JointLaw, d: int) -> tuple[np.ndarray, list[str]]:
    """``A`` of ``x(k+1) = A x(k)`` for one joint and its state names.

    The constant disturbance is left out: it is an input, and with it the error
    system is ``A`` plus a constant, which does not change stability.
    """
    loop = loop_of(law)
    assert loop is not None, law   # callers pass laws with a linear model
    names = loop.states(d)
    A = np.zeros((len(names), len(names)))
    for j, name in enumerate(names):
        x = {n: 0.0 for n in names}
        x[name] = 1.0
        nxt = loop.step(p, d, x)
        A[:, j] = [nxt[n] for n in names]
    return A, names


def spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def verdict(radius: float) -> str:
    """``stable`` (< 1 − tol), ``marginal`` (within tol of 1) or ``unstable``."""
    if radius < 1.0 - MARGINAL_TOL:
        return "stable"
    return "marginal" if radius <= 1.0 + MARGINAL_TOL else "unstable"


def joint_laws(gains: Any, law: Any, h: float, relaxation: float, inertia: np.ndarray) -> list[JointLaw]:
    """Per-joint :class:`JointLaw` of ``law`` from a :class:`~.laws.gains.GainSet`."""
    loop = loop_of(law)
    assert loop is not None, law   # callers pass laws with a linear model
    return [loop.joint(gains, i, h, relaxation, inertia[i]) for i in range(len(inertia))]


def law_report(gains: Any, law: Any, h: float, relaxation: float, inertia: np.ndarray,
               delays: Iterable[int] = DELAYS) -> dict[int, dict[str, Any]]:
    """``{d: {"radius": [per joint], "max": r, "verdict": ...}}`` of one law."""
    per = joint_laws(gains, law, h, relaxation, inertia)
    out: dict[int, dict[str, Any]] = {}
    for d in delays:
        radii = [spectral_radius(closed_loop_matrix(law, p, d)[0]) for p in per]
        out[d] = {"radius": radii, "max": max(radii), "verdict": verdict(max(radii))}
    return out


def delay_report(gains: Any, h: float, relaxation: float, inertia: np.ndarray, loops: dict[str, LinearLoop | None],
                 delays: Iterable[int] = DELAYS) -> dict[str, Any]:
    """``{law: {d: {...}} | None}`` for one gain set; ``loops`` maps law names to their
    :class:`LinearLoop` (``laws.linear_loops()``: every registered law).

    None: the law has no linear model (``Law.linear`` is None) or the gain set lacks one of its keys.
    """
    from stoftsmc_base.errors import ConfigError

    out: dict[str, Any] = {}
    for name, loop in loops.items():
        if loop is None:
            out[name] = None
            continue
        try:
            out[name] = law_report(gains, loop, h, relaxation, inertia, delays)
        except ConfigError:
            out[name] = None
    return out
