"""The closed loop of a law on a two-mass (elastic) joint: spectral radius per joint (docs/elastic-joints.md §8).

:mod:`.delay` analyses the laws on a rigid joint. With the gears' springs in the controller's
model (``robot.joint_stiffness`` K, ``robot.motor_inertia`` Jm) each joint i is, linearised
about rest (gravity cancelled by the law's model, no spring damping: the worst case)::

    Jm θ̈m = τ − K (θm − q)          M q̈ = K (θm − q)          (M = M(q0)_ii)

discretised exactly over a tick with the torque held (zero-order hold, matrix exponential), the
torque acting ``d`` ticks after it was computed. The drives report (``dual``) the link position
and the motor velocity. The laws' linear parts, as in :mod:`.delay` (the FTSMC's ``C2 sig^α``
and the STO's ``L1``, ``L2`` switching terms left out; reference 0):

* ``rigid`` (sto-ftsmc-dc, sto-lsmc-dc): the state predicted over the delay with the torques in
  flight and z3 (doc delay-compensation P1), ``u = [(1 + h c1) e2 + c1 e1 − λ s]/h − z3``,
  ``τ = m u`` with m the law's inertia (M, plus ``robot.armature``), the STO (eq. 12, linear part)
  on x2 = the motor velocity (velocity actual), fed the acting torque; sto-ftsmc and sto-lsmc the
  same without the prediction, the STO fed the commanded torque;
* ``elastic`` (sto-ftsmc-ej): the same on the link with x2 = v̂, the low-passed link difference
  (doc eq. E1), m = M + Jm, plus ``−Kf (θ̇m − v̂)`` (eq. E3);
* ``elastic`` on the motor side (sto-ftsmc-ej-motor, ``bus.cia402.feedback: motor``): the same law
  on q̂ = θm − δ̂ (doc eq. E4) with its own gains (``elastic_motor``). Linearised about rest with
  reference 0, δ̂ = (M a_ref + nle)/K has no part in the state but gravity's gradient over K (cancelled
  with gravity, as for every law here; under 1 % of θm on ur5.yaml), so q̂ = θm: the law closes its
  loop on the motor angle, v̂ the low-passed motor difference.

The state is collected by columns from the one-tick update (it is linear), as in :mod:`.delay`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

STATES = ("q", "v", "qm", "vm", "z2", "z3", "vf", "qp")   # plant, observer, link filter, previous link position


@dataclass(frozen=True)
class TwoMassJoint:
    """One joint's two-mass model and law parameters (SI, joint side)."""

    h: float
    link_inertia: float      # kg·m², M(q0)_ii
    motor_inertia: float     # kg·m², Jm
    stiffness: float         # N·m/rad, K
    c1: float
    lam: float
    L3: float
    L4: float
    law_inertia: float       # kg·m², the m of τ = m u
    elastic: bool = False    # the elastic law (link velocity filter, fast damping)
    kf: float = 0.0          # N·m·s/rad
    filter_a: float = 1.0    # a of eq. E1
    damping: float = 0.0     # N·m·s/rad, the spring's own (0: the worst case)
    compensated: bool = True  # the -dc prediction and the STO fed the acting torque; False: the paper's laws
    motor_side: bool = False  # the elastic law's position is the motor's θm (motor-only drives), not the link's


def plant_step(p: TwoMassJoint) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)``: ``[q, v, qm, vm](k+1) = Ad x(k) + Bd τ`` with τ held over the tick (exact)."""
    K, M, J, c = p.stiffness, p.link_inertia, p.motor_inertia, p.damping
    A = np.array([[0.0, 1.0, 0.0, 0.0], [-K / M, -c / M, K / M, c / M], [0.0, 0.0, 0.0, 1.0],
                  [K / J, c / J, -K / J, -c / J]])
    B = np.array([0.0, 0.0, 0.0, 1.0 / J])
    # exp of the augmented [[A, B], [0, 0]] gives both at once
    aug = np.zeros((5, 5))
    aug[:4, :4], aug[:4, 4] = A * p.h, B * p.h
    E = _expm(aug)
    return E[:4, :4], E[:4, 4]


def _expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a Taylor series (small, well-scaled X)."""
    s = max(0, math.ceil(math.log2(max(float(np.abs(X).sum(axis=1).max()), 1e-300))) + 1)
    Y = X / 2.0**s
    out, term = np.eye(len(X)), np.eye(len(X))
    for k in range(1, 20):
        term = term @ Y / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def _step(p: TwoMassJoint, d: int, x: dict[str, float], Ad: np.ndarray, Bd: np.ndarray) -> dict[str, float]:
    h = p.h
    q, vm = (x["qm"] if p.motor_side else x["q"]), x["vm"]
    out = dict(x)
    if p.elastic:
        vf = x["vf"] + p.filter_a * ((q - x["qp"]) / h - x["vf"])    # eq. E1
        out["vf"], out["qp"], x2 = vf, q, vf
    else:
        x2 = vm
    # the torques in flight, oldest first, as accelerations of the law's model
    flight = [x[f"t{j}"] / p.law_inertia for j in range(d, 0, -1)]
    e1, e2 = -q, -x2
    for a in (flight if p.compensated else ()):       # doc delay-compensation eq. P1
        e1, e2 = e1 - h * (-e2), e2 - h * (a + x["z3"])
    s = e2 + p.c1 * e1
    u = ((1.0 + h * p.c1) * e2 + p.c1 * e1 - p.lam * s) / h - x["z3"]
    tau = p.law_inertia * u
    if p.elastic:
        tau -= p.kf * (vm - x2)                         # eq. E3
    acting = x[f"t{d}"] if d else tau
    fed = acting if p.compensated else tau             # the paper's laws feed the STO the commanded torque
    xt = x2 - x["z2"]                                   # STO (eq. 12), linear part
    out["z2"] = x["z2"] + h * (fed / p.law_inertia + x["z3"]) + p.L3 * xt
    out["z3"] = x["z3"] + p.L4 * xt
    nxt = Ad @ np.array([x["q"], x["v"], x["qm"], vm]) + Bd * acting
    out["q"], out["v"], out["qm"], out["vm"] = (float(v) for v in nxt)
    if d:
        for j in range(d, 1, -1):
            out[f"t{j}"] = x[f"t{j - 1}"]
        out["t1"] = tau
    return out


def closed_loop_matrix(p: TwoMassJoint, d: int) -> np.ndarray:
    names = list(STATES) + [f"t{j}" for j in range(1, d + 1)]
    Ad, Bd = plant_step(p)
    A = np.zeros((len(names), len(names)))
    for j, name in enumerate(names):
        x = {n: 0.0 for n in names}
        x[name] = 1.0
        nxt = _step(p, d, x, Ad, Bd)
        A[:, j] = [nxt[n] for n in names]
    return A


def radius(p: TwoMassJoint, d: int) -> float:
    """Spectral radius of the joint's closed loop; the rigid law's link filter states are decoupled (0)."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(p, d)))))


def joints(law: Any, gains: Any, h: float, relaxation: float, link_inertia: np.ndarray, motor_inertia: np.ndarray,
           stiffness: np.ndarray, armature: np.ndarray | None) -> list[TwoMassJoint] | None:
    """Per-joint :class:`TwoMassJoint` of a registered law class, or None when it has no two-mass loop
    here (only the delay-compensated STO laws, sto-ftsmc-ej and sto-ftsmc-ej-motor have one) or the
    gain set lacks its keys. The elastic laws are those whose gains have an :class:`ElasticGains`
    section; a law that works with motor feedback only closes its loop on θm."""
    from stoftsmc_base.errors import ConfigError

    from .delay import SlidingLoop
    from .laws.sto_ftsmc_ej import ElasticGains

    n = len(link_inertia)
    arm = np.zeros(n) if armature is None else np.asarray(armature, dtype=float)
    key = next((k for k, f in law.Gains.model_fields.items() if f.annotation is ElasticGains), None)
    try:
        if key is not None and tuple(law.feedback) in (("dual",), ("motor",)):
            e = getattr(gains, key)
            a = 1.0 - math.exp(-2.0 * math.pi * e.link_filter_hz * h)
            lam = relaxation if e.relaxation is None else e.relaxation
            motor = tuple(law.feedback) == ("motor",)
            return [TwoMassJoint(h, link_inertia[i], motor_inertia[i], stiffness[i], float(e.C1[i]), float(lam),
                                 float(e.L3[i]), float(e.L4[i]), link_inertia[i] + motor_inertia[i], True,
                                 float(e.Kf[i]), a, motor_side=motor) for i in range(n)]
        loop = law.linear
        if isinstance(loop, SlidingLoop) and loop.observer:
            c1, sto = getattr(gains, loop.c1_key).C1, gains.sto
            return [TwoMassJoint(h, link_inertia[i], motor_inertia[i], stiffness[i], float(c1[i]), float(relaxation),
                                 float(sto.L3[i]), float(sto.L4[i]), link_inertia[i] + arm[i],
                                 compensated=loop.compensated) for i in range(n)]
    except ConfigError:               # a gain set without the law's key: not analysed
        return None
    return None


def report(laws: dict[str, Any], gains: Any, h: float, relaxation: float, link_inertia: np.ndarray,
           motor_inertia: np.ndarray, stiffness: np.ndarray, armature: np.ndarray | None,
           d: int) -> dict[str, dict[str, Any] | None]:
    """``{law: {"radius": [per joint], "max": r, "verdict": ...} | None}`` at delay ``d`` (check-config [7])."""
    from .delay import verdict

    out: dict[str, dict[str, Any] | None] = {}
    for name, law in laws.items():
        per = joints(law, gains, h, relaxation, link_inertia, motor_inertia, stiffness, armature)
        if per is None:
            out[name] = None
            continue
        radii = [radius(p, d) for p in per]
        out[name] = {"radius": radii, "max": max(radii), "verdict": verdict(max(radii))}
    return out
