"""One control tick: velocity source → law → saturation → observer update.

:class:`Controller` is the single implementation the offline simulator, the
daemon and replay all call. It is pure: inputs are arrays, outputs are arrays
in :attr:`Controller.out`, state is the observer's; no I/O, no clock, and the
tick allocates nothing of its own (pinocchio returns fresh arrays for ``nle``
and ``aba``; that is the only allocation left).

Velocity sources (our option; ``drive`` is the paper's measured x2):

``drive``
    the drive's velocity-actual is ``x2`` for the law and the observer.
``difference``
    ``x2(k) = (q(k) − q(k−1)) / h``; zero at k = 0 (the arm starts at rest).
``observer``
    the observer is fed the difference velocity and the law uses the STO's
    ``z2(k)`` (so only laws with an STO accept it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, GainSet
from ..errors import ConfigError
from ..model import RobotModel
from .laws import ComputedTorqueLaw, PDGravityLaw, SlidingModeLaw
from .observers import DelayedEstimator, SuperTwistingObserver

STO_LAWS = ("sto-ftsmc", "sto-lsmc")


@dataclass
class TickOutput:
    """What one tick computed, per joint ``(n,)``; preallocated and overwritten each tick."""

    v: np.ndarray        # rad/s, the velocity the law used
    e1: np.ndarray       # rad, x_r − q (eq. 6)
    e2: np.ndarray       # rad/s, ẋ_r − v
    s: np.ndarray        # rad/s, sliding variable (eq. 21 / 33); zero for the baselines
    z2: np.ndarray       # rad/s, observer velocity estimate at the start of the tick
    z3: np.ndarray       # rad/s², disturbance estimate used by the law (eq. 24)
    tau_cmd: np.ndarray  # N·m, law output
    tau: np.ndarray      # N·m, applied after saturation
    saturated: int = 0   # bit i set: joint i was clipped this tick

    @classmethod
    def zeros(cls, n: int) -> "TickOutput":
        return cls(*(np.zeros(n) for _ in range(8)))


class Controller:
    """The configured law with its estimator, velocity source and torque limits."""

    def __init__(self, model: RobotModel, law: str, gains: GainSet, h: float, torque_limit: np.ndarray,
                 velocity_source: str = "drive", relaxation: float = 0.0):
        n = model.n
        if velocity_source == "observer" and law not in STO_LAWS:
            raise ConfigError(f"controller.velocity_source: 'observer' needs an STO law ({', '.join(STO_LAWS)}), not {law}")
        self.model, self.law_name, self.h, self.n = model, law, h, n
        self.velocity_source = velocity_source
        self.limit = np.array(torque_limit, dtype=np.float64)
        self._neg_limit = -self.limit
        self.observer: SuperTwistingObserver | DelayedEstimator | None = None
        self.smc: SlidingModeLaw | None = None
        if law in ("sto-ftsmc", "dem-ftsmc"):
            self.smc = SlidingModeLaw(h, gains.ftsmc_C1, gains.ftsmc_C2, gains.alpha, relaxation)
        elif law == "sto-lsmc":
            self.smc = SlidingModeLaw(h, gains.lsmc_C1, None, 1.0, relaxation)
        elif law == "computed-torque":
            self.ctc = ComputedTorqueLaw(gains.ctc_Kp, gains.ctc_Kd)
        elif law == "pd-gravity":
            self.pdg = PDGravityLaw(gains.pd_Kp, gains.pd_Kd)
        else:
            raise ConfigError(f"controller.law: unknown law {law!r}")
        if law in STO_LAWS:
            self.observer = SuperTwistingObserver(gains.sto, h, n)
        elif law == "dem-ftsmc":
            self.observer = DelayedEstimator(h, n)
        self.out = TickOutput.zeros(n)
        self._u = np.zeros(n)
        self._x2 = np.zeros(n)
        self._q_prev = np.zeros(n)
        self._zero = np.zeros(n)
        self.k = 0

    @classmethod
    def from_config(cls, cfg: Config, model: RobotModel, law: str | None = None, gains: str | None = None) -> "Controller":
        limit = cfg.robot.torque_limit if cfg.robot.torque_limit is not None else model.effort_limit
        return cls(model, law or cfg.controller.law, cfg.gains(gains), cfg.h, limit,
                   cfg.controller.velocity_source, cfg.controller.relaxation)

    def reset(self, q0: np.ndarray, z2: np.ndarray | None = None, z3: np.ndarray | None = None) -> None:
        """Start at measured pose ``q0`` (rad) with the observer state ``(z2, z3)`` (zero by default)."""
        self._q_prev[:] = q0
        if self.observer is not None:
            self.observer.reset(z2, z3)
        self.k = 0

    def step(self, q: np.ndarray, v_meas: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray,
             a_ref: np.ndarray) -> np.ndarray:
        """One tick k: returns the applied torque ``τ(k)`` (N·m), fills :attr:`out`.

        ``q`` rad, ``v_meas`` rad/s (the drive's velocity-actual; ignored by the
        ``difference`` and ``observer`` sources), references in rad, rad/s, rad/s².
        """
        out, model, obs = self.out, self.model, self.observer
        # x2: the measured velocity fed to the observer (and to the law unless source = observer)
        x2 = self._x2
        if self.velocity_source == "drive":
            x2[:] = v_meas
        elif self.k == 0:
            x2[:] = 0.0
        else:
            np.subtract(q, self._q_prev, out=x2)
            x2 /= self.h
        self._q_prev[:] = q
        if obs is not None:
            out.z2[:] = obs.z2
        v = out.z2 if self.velocity_source == "observer" else x2
        out.v[:] = v
        np.subtract(q_ref, q, out=out.e1)
        np.subtract(v_ref, v, out=out.e2)

        if self.smc is not None:
            if isinstance(obs, DelayedEstimator):
                out.z3[:] = obs.estimate_from(out.e2)
            else:
                out.z3[:] = obs.z3
            self.smc.surface(out.e1, out.e2, out.s)
            u = self.smc.acceleration(out.e1, out.e2, out.s, a_ref, out.z3, self._u)
            np.dot(model.mass_matrix(q), u, out=out.tau_cmd)
            out.tau_cmd += model.nle(q, v)
        elif self.law_name == "computed-torque":
            u = self.ctc.acceleration(out.e1, out.e2, a_ref, self._u)
            np.dot(model.mass_matrix(q), u, out=out.tau_cmd)
            out.tau_cmd += model.nle(q, v)
        else:
            self.pdg.torque(out.e1, out.e2, model.gravity(q), out.tau_cmd)

        np.clip(out.tau_cmd, self._neg_limit, self.limit, out=out.tau)
        out.saturated = _saturation_bits(out.tau_cmd, self.limit)

        if obs is not None:
            # The observer sees the torque actually applied (after saturation).
            drift = model.aba(q, x2, out.tau)
            if isinstance(obs, DelayedEstimator):
                obs.update(out.e2, a_ref, drift)
            else:
                obs.update(x2, drift)
        self.k += 1
        return out.tau


def _saturation_bits(tau_cmd: np.ndarray, limit: np.ndarray) -> int:
    bits = 0
    for i in range(len(limit)):
        if abs(tau_cmd[i]) > limit[i]:
            bits |= 1 << i
    return bits
