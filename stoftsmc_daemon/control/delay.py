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
  ``d − z3 = u(k−1) − u(k−1−d)`` (exact for d = 0).
* PD + g: ``u = (Kp e1 + Kd e2)/m`` with ``m`` the joint's diagonal inertia at the
  configured initial position (gravity cancels).
* computed torque: ``u = Kp e1 + Kd e2`` (ẍr and nle cancel).

The matrices are built column by column from these update rules (the rules are
linear), so each law is written once, as above. Hand-derived checks: for
STO-LSMC with d = 0 the eigenvalues are {λ, 1 − h c1} ∪ eig(eq. 13's A); with
d = 1, λ = 0 and an exact disturbance estimate, ``s(k+1) = s(k) − s(k−1)`` up to
O(h c1): z² − z + 1 = 0, |z| = 1 (marginal); in general z² − z + (1 − λ) = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LAWS = ("sto-ftsmc", "sto-lsmc", "dem-ftsmc", "pd-gravity", "computed-torque")
COMPENSATED = ("sto-ftsmc-dc", "sto-lsmc-dc")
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


def _names(law: str, d: int) -> list[str]:
    """State vector of ``law``'s loop: errors, estimator states, the inputs in flight."""
    names = ["e1", "e2"]
    if law in ("sto-ftsmc", "sto-lsmc", "sto-ftsmc-dc", "sto-lsmc-dc"):
        names += ["x2t", "x3t"]
    depth = d + 1 if law == "dem-ftsmc" else d
    return names + [f"u{j}" for j in range(1, depth + 1)]   # u_j = u(k − j)


def _step(law: str, p: JointLaw, d: int, x: dict) -> dict:
    """One tick of the linear closed loop (see the module docstring); ``x`` by state name."""
    h, e1, e2 = p.h, x["e1"], x["e2"]
    hist = lambda j: x[f"u{j}"]  # noqa: E731 - u(k − j)
    s = e2 + p.c1 * e1
    if law in ("pd-gravity", "computed-torque"):
        u = p.kp * e1 + p.kd * e2
        if law == "pd-gravity":
            u /= p.inertia
    else:
        if law == "dem-ftsmc":
            x3t = hist(1) - p.gain * hist(1 + d)
        elif law == "exact-lsmc":      # analysis only: z3 = d exactly (the e2 loop on its own)
            x3t = 0.0
        else:
            x3t = x["x3t"]
        p1, p2 = e1, e2
        if law.endswith("-dc"):
            # predict e1, e2 at k + d with the model, z3 and the inputs in flight (delay-compensation.md)
            for j in range(d):
                p1, p2 = p1 + h * p2, p2 - h * (hist(d - j) - x3t)
            s = p2 + p.c1 * p1
        u = ((1.0 + h * p.c1) * p2 + p.c1 * p1 - p.lam * s) / h - (0.0 - x3t)  # z3 = d − x̃3, d ≡ 0 here
    acting = u if d == 0 else hist(d)
    out = {"e1": e1 + h * e2, "e2": e2 - h * p.gain * acting}
    if "x2t" in x:
        fed = acting if law.endswith("-dc") else u
        out["x2t"] = (1.0 - p.L3) * x["x2t"] + h * x["x3t"] + h * (p.gain * acting - fed)
        out["x3t"] = x["x3t"] - p.L4 * x["x2t"]
    depth = sum(1 for k in x if k.startswith("u"))
    if depth:
        out["u1"] = u
        for j in range(2, depth + 1):
            out[f"u{j}"] = hist(j - 1)
    return out


def closed_loop_matrix(law: str, p: JointLaw, d: int) -> tuple[np.ndarray, list[str]]:
    """``A`` of ``x(k+1) = A x(k)`` for one joint and its state names.

    The constant disturbance is left out: it is an input, and with it the error
    system is ``A`` plus a constant, which does not change stability.
    """
    names = _names(law, d)
    A = np.zeros((len(names), len(names)))
    for j, name in enumerate(names):
        x = {n: 0.0 for n in names}
        x[name] = 1.0
        nxt = _step(law, p, d, x)
        A[:, j] = [nxt[n] for n in names]
    return A, names


def spectral_radius(A: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def verdict(radius: float) -> str:
    """``stable`` (< 1 − tol), ``marginal`` (within tol of 1) or ``unstable``."""
    if radius < 1.0 - MARGINAL_TOL:
        return "stable"
    return "marginal" if radius <= 1.0 + MARGINAL_TOL else "unstable"


def joint_laws(gains, law: str, h: float, relaxation: float, inertia: np.ndarray) -> list[JointLaw]:
    """Per-joint :class:`JointLaw` of ``law`` from a :class:`~stoftsmc_daemon.config.GainSet`."""
    n = len(gains.ftsmc.C1)
    out = []
    for i in range(n):
        c1 = gains.lsmc.C1[i] if law.startswith("sto-lsmc") else gains.ftsmc.C1[i]
        if law == "pd-gravity":
            kp, kd = gains.pd.Kp[i], gains.pd.Kd[i]
        elif law == "computed-torque":
            kp, kd = gains.ctc.Kp[i], gains.ctc.Kd[i]
        else:
            kp = kd = 0.0
        out.append(JointLaw(h=h, c1=float(c1), lam=float(relaxation), L3=float(gains.sto.L3[i]),
                            L4=float(gains.sto.L4[i]), kp=float(kp), kd=float(kd), inertia=float(inertia[i])))
    return out


def delay_report(gains, h: float, relaxation: float, inertia: np.ndarray, laws=LAWS,
                 delays=DELAYS) -> dict:
    """``{law: {d: {"radius": [per joint], "max": r, "verdict": ...}}}`` for one gain set."""
    out: dict = {}
    for law in laws:
        per = joint_laws(gains, law, h, relaxation, inertia)
        out[law] = {}
        for d in delays:
            radii = [spectral_radius(closed_loop_matrix(law, p, d)[0]) for p in per]
            r = max(radii)
            out[law][d] = {"radius": radii, "max": r, "verdict": verdict(r)}
    return out
