"""STO-FTSMC-EJ-M: the elastic-joint law for drives with the motor encoder only (docs/elastic-joints.md §6b).

With ``bus.cia402.feedback: motor`` position actual (0x6064) and velocity actual (0x606C) are the
motor's θm, θ̇m (through the gear); the link is not measured. Its position is the motor's less the
spring's deflection under the torque it carries on the slow manifold (doc eq. E4)::

    q̂ = θm − δ̂,   δ̂ = (M_link(θm) q̈_r + nle(θm, θ̇m)) / K,   M_link = M(q) (the URDF's, without Jm)

with K = ``robot.joint_stiffness`` (the controller's model, not the plant's). On q̂ the law is
sto-ftsmc-ej unchanged (eq. E1–E3: the slow STO-FTSMC, the fast damping −Kf (θ̇m − v̂)); its link
filter ``link_filter_hz`` sits just above the tracking band and below the joint resonance (40 Hz with
ur5.yaml's springs: 36–101 Hz), so ``θ̇m − v̂``, the motor velocity's high-passed part, carries the
spring's swing that E3 damps. Its gains are ``gains.<set>.elastic_motor`` (sto-ftsmc-ej's schema).
δ̂ needs no state: every tick computes it from this tick's feedback and reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stoftsmc_base.config_schema import Section
from stoftsmc_base.errors import ConfigError

from .sto_ftsmc_ej import ElasticGains, StoFtsmcEj


class MotorGains(Section):
    elastic_motor: ElasticGains


class _AsElastic:
    """A gain set seen by sto-ftsmc-ej's ``set_gains``: its ``elastic`` is this law's ``elastic_motor``."""

    def __init__(self, gains: Any) -> None:
        self.elastic = gains.elastic_motor


class StoFtsmcEjMotor(StoFtsmcEj):
    name = "sto-ftsmc-ej-motor"
    group = "other"     # motor feedback only: not in tune --law all (it tunes on the config's drives); compare runs it
    # its own key (sto-ftsmc-ej's class attribute is inferred as that law's Gains, not Law's ClassVar)
    Gains = MotorGains  # type: ignore[assignment]
    feedback = ("motor",)
    on_gap = StoFtsmcEj.on_gap + "; the deflection model is algebraic (no state to carry)"
    on_stale = StoFtsmcEj.on_stale + "; the deflection on the predicted motor position"

    def __init__(self, model: Any, gains: Any, h: float, buf: np.ndarray, relaxation: float = 0.0,
                 delay_ticks: int = 0, own: np.ndarray | None = None) -> None:
        k, jm = getattr(model, "joint_stiffness", None), getattr(model, "motor_inertia", None)
        if k is None or jm is None:
            raise ConfigError(f"robot.joint_stiffness: {self.name} needs robot.joint_stiffness and "
                              f"robot.motor_inertia (its deflection model), got "
                              f"{'none' if k is None else 'no robot.motor_inertia'}")
        self.k_inv = 1.0 / np.asarray(k, dtype=float)
        self.jm = np.asarray(jm, dtype=float)
        super().__init__(model, gains, h, buf, relaxation, delay_ticks, own)
        n = self.n
        self.delta, self.q_link, self._jm_a = np.zeros(n), np.zeros(n), np.zeros(n)

    def set_gains(self, gains: Any) -> None:
        super().set_gains(_AsElastic(gains))

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        m, d = self.model, self.delta
        # doc eq. E4 on the motor's angle and velocity; the model's M carries diag(Jm), taken off again
        np.dot(m.mass_matrix(q), a_ref, out=d)
        np.multiply(self.jm, a_ref, out=self._jm_a)
        np.subtract(d, self._jm_a, out=d)
        np.add(d, m.nle(q, self._v), out=d)
        np.multiply(d, self.k_inv, out=d)
        np.subtract(q, d, out=self.q_link)
        return super().step(self.q_link, q_ref, v_ref, a_ref, k)
