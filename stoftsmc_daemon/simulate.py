"""Closed-loop offline simulation: the controller against the simulated plant.

Per tick k (the same order as the daemon: measure → control → actuate)::

    q(k), v(k) = plant.measure()
    τ(k)       = controller.step(q(k), v(k), x_r(k), ẋ_r(k), ẍ_r(k))
    plant.step(τ(k))                      # ZOH; acts over [k+d, k+d+1) with the drive's delay d

The true lumped disturbance of eq. 5, ``d(k) = (x2(k+1) − x2(k))/h − (f + M⁻¹τa)(k)``
in the controller's model and the true states, with ``τa`` the setpoint acting over the
tick (``τ(k − d)``), is recorded when asked for (for figures and logs), at the cost of one
extra ``aba`` per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stoftsmc_base.errors import RuntimeFault

from .config import Config
from .control.controller import Controller
from .model import RobotModel
from .plant import Plant
from .reference.kinds import make_reference


@dataclass
class SimResult:
    """Per-tick arrays of one run, ``(N, n)`` unless noted."""

    law: str
    case: str
    h: float
    t: np.ndarray            # (N,) s
    q: np.ndarray            # measured position, rad (what the law ran on)
    q_ref: np.ndarray
    e1: np.ndarray           # rad, the controller's x_r − q (at the encoder)
    tau_cmd: np.ndarray      # N·m
    tau: np.ndarray          # N·m applied
    z3: np.ndarray           # rad/s², disturbance estimate used by the law
    saturated: np.ndarray    # (N,) int bits
    d_true: np.ndarray | None = None       # rad/s², true lumped disturbance d of eq. 5
    tau_d_true: np.ndarray | None = None   # N·m, M(q) d: the disturbance as a torque
    tau_d_hat: np.ndarray | None = None    # N·m, M(q) z3: the estimate as a torque (Figure 3)
    q_true: np.ndarray | None = None       # rad, the plant's true link position at the measurement
    extra: dict = field(default_factory=dict)

    @property
    def e1_true(self) -> np.ndarray:
        """rad, ``x_r − q_true``: the arm's own tracking error (the metrics' e1)."""
        assert self.q_true is not None
        return self.q_ref - self.q_true


def simulate(cfg: Config, case: str, law: str | None = None, gains: str | None = None,
             duration: float | None = None, seed: int | None = None, integrator: str | None = None,
             with_disturbance: bool = False, sink=None, feedback: str | None = None) -> SimResult:
    """Run ``law`` (default: the config's) on ``case`` for ``duration`` s (default: the case's).

    ``sink(k, q, refs, controller, d_true, q_true, q_motor)``, if given, is called every tick
    after the plant step (the logger hooks in here); ``d_true`` is this tick's true
    disturbance when ``with_disturbance`` is set, else None; ``q_true`` the plant's true
    link position when ``q`` was measured (always recorded: ``res.q_true``); ``q_motor`` the
    motor encoder's angle a dual-encoder drive reports beside ``q`` (0x60E4), None with a
    single-encoder drive. ``feedback``
    overrides what the simulated drives measure (``bus.cia402.feedback``; compare runs each law
    on the feedback it declares).
    """
    case_cfg = cfg.cases[case]
    duration = case_cfg.duration if duration is None else duration
    h = cfg.h
    n_ticks = int(round(duration / h))
    model = RobotModel.of_robot(cfg.robot)
    ctrl = Controller.from_config(cfg, model, law=law, gains=gains)
    plant = Plant.from_config(cfg, case, integrator=integrator, seed=seed, feedback=feedback)
    q0 = cfg.robot.initial_position
    plant.reset(q0)
    times = np.arange(n_ticks) * h
    ref = make_reference(case_cfg.reference, q0, model=model, h=h, duration=duration)
    q_ref, v_ref, a_ref = ref.table(times)

    n = model.n
    res = SimResult(ctrl.law_name, case, h, times, np.zeros((n_ticks, n)), q_ref, np.zeros((n_ticks, n)),
                    np.zeros((n_ticks, n)), np.zeros((n_ticks, n)), np.zeros((n_ticks, n)),
                    np.zeros(n_ticks, dtype=np.int64))
    res.q_true = np.zeros((n_ticks, n))
    if with_disturbance:
        res.d_true = np.zeros((n_ticks, n))
        res.tau_d_true = np.zeros((n_ticks, n))
        res.tau_d_hat = np.zeros((n_ticks, n))
        q_true, v_true = np.zeros(n), np.zeros(n)
    ctrl.reset(q0)
    out = ctrl.out
    q_motor = plant.motor_measured if plant.feedback == "dual" else None   # measure() fills it in place
    for k in range(n_ticks):
        qm, vm = plant.measure()
        res.q_true[k] = plant.q
        tau = ctrl.step(qm, vm, q_ref[k], v_ref[k], a_ref[k])
        if not math.isfinite(tau.sum()):  # NaN survives clipping; inf sums to inf
            raise RuntimeFault(f"tick {k}: non-finite torque {tau.tolist()} from {ctrl.law_name}; simulation stopped")
        res.q[k] = qm
        res.e1[k] = out.e1
        res.tau_cmd[k] = out.tau_cmd
        res.tau[k] = tau
        res.z3[k] = out.z3
        res.saturated[k] = out.saturated
        if with_disturbance:
            q_true[:] = plant.q
            v_true[:] = plant.v
        plant.step(tau)
        if with_disturbance:
            drift = model.aba(q_true, v_true, plant.tau_acting)
            res.d_true[k] = (plant.v - v_true) / h - drift
            m = model.mass_matrix(qm)
            res.tau_d_true[k] = m @ res.d_true[k]
            res.tau_d_hat[k] = m @ out.z3
        if sink is not None:
            sink(k, qm, (q_ref[k], v_ref[k], a_ref[k]), ctrl, res.d_true[k] if with_disturbance else None,
                 res.q_true[k], q_motor)
    return res
