"""STO-FTSMC-EJ: STO-FTSMC for elastic (two-mass) joints, a composite law (docs/elastic-joints.md; beyond the paper).

Slow part: the delay-compensated STO-FTSMC (eq. 12 + 21–24 on the predicted state, doc
delay-compensation eq. P1–P4) on the *link*: its position is position actual (0x6064 of a
dual-encoder drive), its velocity the low-passed difference of it (doc eq. E1), its model
``M(q) + diag(Jm)`` (the motor inertia ``robot.motor_inertia`` moves with the link below the
joint resonance), the STO fed that velocity. Fast part: ``−Kf (θ̇m − v̂)`` (doc eq. E3), with
θ̇m the motor encoder's velocity through the gear (0x606C): it damps the spring, which the slow
part must not see (its observer's bandwidth sits below the resonance: doc §3).

Needs ``bus.cia402.feedback: dual``. Its own persistent state (:data:`..elastic_kernels.STATE`):
the torque in flight (one row, so at most one tick of actuation delay), the link velocity filter
and the previous link position.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import field_validator

from stoftsmc_base.config_schema import Number, Section, Vector
from stoftsmc_base.errors import ConfigError

from .. import elastic_kernels as EK
from .. import law_kernels as K
from .. import predict as P
from .search import EXPONENT, SCALE, SURFACE_C1, Search
from .sliding import SlidingModeLaw, StoGains, check_c1, fill_observer, fill_surface

MAX_DELAY = 1   # the own state's one row of torque in flight (elastic_kernels.FIFO)


class ElasticGains(Section):
    """``gains.<set>.elastic``: the observer (eq. 12), the surface (eq. 21), the fast damping and the link filter."""

    L1: Vector(0, lo_open=True)
    L2: Vector(0, lo_open=True)
    L3: Vector(0, lo_open=True)
    L4: Vector(0, lo_open=True)
    C1: Vector(0, lo_open=True)
    C2: Vector(0, lo_open=True)
    alpha: Number(0, 1, lo_open=True, hi_open=True) = 2.0 / 3.0
    Kf: Vector(0)                                        # N·m·s/rad, on θ̇m − v̂ (doc eq. E3)
    link_filter_hz: Number(0, lo_open=True) = 300.0      # Hz, first-order low-pass of the link difference
    relaxation: Number(0, 1, hi_open=True) | None = None  # λ of this law; None: controller.relaxation

    # tune's search (the fast damping differs by joint size: one factor on the set's values)
    search: ClassVar[dict[str, Search]] = {"C1": SURFACE_C1, "alpha": EXPONENT, "Kf": SCALE,
                                           "link_filter_hz": Search(lo=100.0, hi=1000.0),
                                           "relaxation": Search(lo=0.9, hi=0.99, log=False)}

    c1_below_1_over_h = field_validator("C1")(check_c1)


class Gains(Section):
    elastic: ElasticGains


class StoFtsmcEj(SlidingModeLaw):
    name = "sto-ftsmc-ej"
    group = "compensated"
    Gains = Gains
    linear = None     # the rigid joint loop of check-config [6] does not describe it (doc §5)
    has_observer = True
    feedback = ("dual",)
    state = EK.STATE
    on_gap = ("STO propagated over the held periods with the torque last output (eq. 12 sub-steps, correction "
              "zero); the link-velocity filter differences over the elapsed time; eq. P3 for the next period h; "
              "rate limit over the elapsed time")
    on_stale = ("STO correction skipped on the stale joint (open-loop eq. 12, z3 held); the law and its link "
                "filter run on the predicted position; the motor damping on the held velocity actual")

    def __init__(self, model: Any, gains: Any, h: float, buf: np.ndarray, relaxation: float = 0.0,
                 delay_ticks: int = 0, own: np.ndarray | None = None) -> None:
        if delay_ticks > MAX_DELAY:
            raise ConfigError(f"controller.actuation_delay_ticks: {self.name} supports at most {MAX_DELAY} tick, "
                              f"got {delay_ticks}")
        self.eg = np.zeros((2, buf.shape[1]))
        jm = getattr(model, "motor_inertia", None)
        if jm is not None:           # robot.motor_inertia: M(q) + diag(Jm), the inertia below the resonance
            model = model.with_armature(jm)
        super().__init__(model, gains, h, buf, relaxation, delay_ticks, own)
        d, n = delay_ticks, self.n
        self.fifo = self.own[EK.FIFO:EK.FIFO + d]  # torques sent, not yet acting (N·m), τ(k−d) first
        self.acc = np.zeros((d, n))
        self.q_hat, self.qr_hat, self.vr_hat = np.zeros(n), np.zeros(n), np.zeros(n)
        self.v_motor = np.zeros(n)             # θ̇m, velocity actual, kept over the prediction
        self._e1, self._e2 = buf[K.E1], buf[K.E2]
        self.warm_up()

    @classmethod
    def warm_up(cls) -> None:
        P.warm_up()
        EK.warm_up()

    def set_gains(self, gains: Any) -> None:
        e = gains.elastic
        fill_surface(self.g, e.C1, e.C2, self.h)
        fill_observer(self.g, StoGains(L1=e.L1, L2=e.L2, L3=e.L3, L4=e.L4), self.h)
        self.alpha = e.alpha
        if e.relaxation is not None:
            self.relaxation = e.relaxation
        self.eg[EK.G_A] = 1.0 - math.exp(-2.0 * math.pi * e.link_filter_hz * self.h)
        self.eg[EK.G_KF] = e.Kf

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        b, m, d, h = self.buf, self.model, self.delay_ticks, self.h
        np.copyto(self.v_motor, self._v)
        EK.link_velocity(b, self.own, self.eg, q, h, k == 0)       # X2 = V = v̂, the link's velocity
        if k == 0:
            self.fifo[:] = m.gravity(q)                  # the drives hold the arm at start (as -dc laws)
        for j in range(d):
            self.acc[j] = m.aba(q, self._x2, self.fifo[j])
        P.predict_ahead(b, q, self.acc, h, self.q_hat)
        P.extrapolate_reference(q_ref, v_ref, a_ref, d * h, self.qr_hat, self.vr_hat)
        K.sliding_mode_acceleration(b, self.g, self.q_hat, self.qr_hat, self.vr_hat, a_ref, h, self.alpha,
                                    self.relaxation, True)
        # The damping joins the command before the output stage, which must run once a tick: its
        # rate limit is relative to the torque last output.
        K.torque_command(b, m.mass_matrix(self.q_hat), m.nle(self.q_hat, self._v))
        bits = EK.add_motor_damping(b, self.own, self.eg, self.v_motor)
        np.copyto(self._v, self.v_motor)                 # the logged v is the input, velocity actual
        np.subtract(q_ref, q, out=self._e1)
        np.subtract(v_ref, self._v, out=self._e2)
        if d:
            self.fifo[:-1] = self.fifo[1:]
            self.fifo[-1] = self._tau
            K.sto_update(b, self.g, self.acc[0], h)
        else:
            K.sto_update(b, self.g, m.aba(q, self._x2, self._tau), h)
        return bits
