"""What the delay-compensated STO laws share (docs/delay-compensation.md, beyond the paper).

With a d-tick actuation delay (``controller.actuation_delay_ticks``: a CiA 402 drive in a
cyclic synchronous mode applies the setpoint received after SYNC k at SYNC k+1, d = 1) the
torque computed at tick k acts over [k+d, k+d+1]. Per tick, in order (doc §7):

1. ``acc[j] = f + M⁻¹ τ(k−d+j)`` at the measured state for the d torques in flight (oldest,
   the one acting now, first);
2. the state at k+d by eq. 5 with z3 for d (doc eq. P1, :func:`..predict.predict_ahead`) and
   the reference at k+d (eq. P2);
3. eq. 24 / 34 on the predicted state, ``s(k+d+1) = λ ŝ(k+d)`` (eq. P3), saturation;
4. τ(k) enters the pipeline, and the STO (eq. 12) is fed the torque acting over [k, k+1],
   ``acc[0]`` (eq. P4).

The buffer's ``E1``/``E2`` hold the measured errors ``x_r − q``, ``ẋ_r − x2`` afterwards (what
logs and metrics report), ``V`` the measured velocity (logged and fed back to the law by replay)
and ``S`` the predicted surface the law used.
With d = 0 this is the paper's law with the STO fed the applied torque.

The pipeline is the law's own state (:data:`PIPELINE`), oldest first: the torque that acted over
the last step's period (what the drives hold through skipped ticks), then the d torques in
flight. It persists and goes with the controller state the log carries at each file start, so
replay can start a rotated series at any file. Hence at most :data:`MAX_DELAY` ticks.

Non-nominal ticks (:attr:`on_gap`, :attr:`on_stale`): over m periods an overrun skipped, the
drives held the torque acting when the gap began (the simulated drive's ``_hold``: with d = 1
the torque latched at the last SYNC acts through the gap, the one sent after it from the late
SYNC), so the STO is carried over them with that torque (``pipe[0]``) by eq. 12's sub-steps
without correction, as for the paper's laws (:class:`.sliding.SlidingModeLaw`); the torques
in flight stay in flight (exact for d ≤ 1; with d = 2 the held periods would also advance
the drive's own pipeline, not modelled). A stale joint's STO correction is skipped
(``law_kernels.sto_update``) and eq. P1 starts from the STO's open-loop state there
(``law_kernels.measure_velocity``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from stoftsmc_base.errors import ConfigError

from .. import law_kernels as K
from .. import predict as P
from ..delay import SlidingLoop
from ..state import Row
from .sliding import SlidingModeLaw

#: the law's own state: the torque pipeline, the acting torque first (N·m)
PIPELINE = (Row("tau_acting", "N*m", True), Row("tau_in_flight_1", "N*m", True), Row("tau_in_flight_2", "N*m", True))
MAX_DELAY = len(PIPELINE) - 1   # the pipeline's rows, less the acting torque


class CompensatedStoLaw(SlidingModeLaw):
    has_observer = True
    group = "compensated"
    state = PIPELINE
    on_gap = ("STO propagated over the held periods with the torque acting when the gap began (eq. 12 "
              "sub-steps, correction zero), torques in flight kept; eq. P3 for the next period h; rate "
              "limit over the elapsed time")
    on_stale = ("STO correction skipped on the stale joint (eq. P4 open loop, z3 held); eq. P1 starts from "
                "that open-loop state: x1 moved on at the last velocity, x2 = z2")

    def __init__(self, model: Any, gains: Any, h: float, buf: np.ndarray, relaxation: float = 0.0,
                 delay_ticks: int = 0, own: np.ndarray | None = None) -> None:
        super().__init__(model, gains, h, buf, relaxation, delay_ticks, own)
        d, n = delay_ticks, self.n
        if d > MAX_DELAY:
            raise ConfigError(f"controller.actuation_delay_ticks: {self.name} supports at most {MAX_DELAY} ticks, "
                              f"got {d}")
        self.pipe = self.own[:d + 1]           # N·m: the torque that acted last, then those in flight
        self.fifo = self.pipe[1:]               # torques sent, not yet acting (N·m), τ(k−d) first
        self.acc = np.zeros((d, n))            # rad/s², f + M⁻¹τ of each torque in flight
        self.q_hat, self.qr_hat, self.vr_hat = np.zeros(n), np.zeros(n), np.zeros(n)
        self.v_meas = np.zeros(n)              # the velocity source's value, kept over the prediction
        self._e1, self._e2 = buf[K.E1], buf[K.E2]
        self.warm_up()   # compile/load the prediction kernels now, not on the real-time loop's first tick

    @classmethod
    def warm_up(cls) -> None:
        P.warm_up()

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        b, m, d, h = self.buf, self.model, self.delay_ticks, self.h
        if k == 0:
            # At start the drives hold the arm with its gravity torque, at the first measured
            # position (so the daemon, sim and replay, which all see that q, start alike)
            self.pipe[:] = m.gravity(q)
        for j in range(d):
            self.acc[j] = m.aba(q, self._x2, self.fifo[j])
        np.copyto(self.v_meas, self._v)
        P.predict_ahead(b, q, self.acc, h, self.q_hat)
        P.extrapolate_reference(q_ref, v_ref, a_ref, d * h, self.qr_hat, self.vr_hat)
        K.sliding_mode_acceleration(b, self.g, self.q_hat, self.qr_hat, self.vr_hat, a_ref, h, self.alpha,
                                    self.relaxation, self.terminal)
        bits = K.torque_from_acceleration(b, m.mass_matrix(self.q_hat), m.nle(self.q_hat, self._v))
        np.copyto(self._v, self.v_meas)
        np.subtract(q_ref, q, out=self._e1)
        np.subtract(v_ref, self._x2, out=self._e2)
        self.pipe[:-1] = self.pipe[1:]          # shift by one tick (numpy copies overlapping slices safely)
        self.pipe[-1] = self._tau               # pipe[0] is now the torque acting over [k, k+1]
        if d:
            K.sto_update(b, self.g, self.acc[0], h)
        else:
            K.sto_update(b, self.g, m.aba(q, self._x2, self._tau), h)
        return bits

    def coast(self, q: np.ndarray, periods: int) -> None:
        """The STO over the held periods with the torque acting when the gap began (``pipe[0]``)."""
        K.sto_coast(self.buf, self.model.aba(q, self._x2, self.pipe[0]), self.h, periods)


def compensated_loop(c1_key: str) -> SlidingLoop:
    return SlidingLoop(c1_key, compensated=True)
