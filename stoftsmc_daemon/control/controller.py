"""One control tick: velocity source → law → saturation → observer update.

:class:`Controller` is the single implementation the offline simulator, the
daemon and replay all call. It is pure: inputs are arrays, outputs are views
in :attr:`Controller.out`, state is the estimator's; no I/O, no clock, and the
tick allocates nothing of its own (pinocchio returns fresh arrays for ``M``,
``nle`` and ``aba``; that is the only allocation left). The arithmetic is in
:mod:`.kernels`.

Laws (``controller.law``): ``sto-ftsmc`` (eq. 12 + 21–24), ``sto-lsmc`` (eq. 12
+ 33–34), ``dem-ftsmc`` (eq. 32 + 21–24), ``pd-gravity`` and
``computed-torque`` (the introduction's conventional baselines).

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

from types import SimpleNamespace

import numpy as np

from ..config import Config, GainSet
from ..errors import ConfigError
from ..model import RobotModel
from . import kernels as K

STO_LAWS = ("sto-ftsmc", "sto-lsmc")
SOURCES = {"drive": K.SRC_DRIVE, "difference": K.SRC_DIFFERENCE, "observer": K.SRC_OBSERVER}


def gain_rows(gains: GainSet, law: str, h: float, n: int) -> np.ndarray:
    """The ``(GROWS, n)`` gain buffer of :mod:`.kernels` for ``law``."""
    g = np.zeros((K.GROWS, n))
    c1 = gains.lsmc_C1 if law == "sto-lsmc" else gains.ftsmc_C1
    g[K.C1] = c1
    g[K.C2] = 0.0 if law == "sto-lsmc" else gains.ftsmc_C2
    g[K.K_E2] = (1.0 + h * c1) / h     # eq. 24's gain on e2
    g[K.K_E1] = c1 / h                 # and on e1
    g[K.C2_H] = g[K.C2] / h
    g[K.HL1] = h * gains.sto.L1
    g[K.HL2] = h * gains.sto.L2
    g[K.L3] = gains.sto.L3
    g[K.L4] = gains.sto.L4
    g[K.KP] = gains.ctc_Kp if law == "computed-torque" else gains.pd_Kp
    g[K.KD] = gains.ctc_Kd if law == "computed-torque" else gains.pd_Kd
    return g


class Controller:
    """The configured law with its estimator, velocity source and torque limits."""

    def __init__(self, model: RobotModel, law: str, gains: GainSet, h: float, torque_limit: np.ndarray,
                 velocity_source: str = "drive", relaxation: float = 0.0):
        n = model.n
        if law not in ("sto-ftsmc", "sto-lsmc", "dem-ftsmc", "pd-gravity", "computed-torque"):
            raise ConfigError(f"controller.law: unknown law {law!r}")
        if velocity_source == "observer" and law not in STO_LAWS:
            raise ConfigError(f"controller.velocity_source: 'observer' needs an STO law ({', '.join(STO_LAWS)}), not {law}")
        self.model, self.law_name, self.h, self.n = model, law, h, n
        self.velocity_source = velocity_source
        self._source = SOURCES[velocity_source]
        self._sliding = law in ("sto-ftsmc", "sto-lsmc", "dem-ftsmc")
        self._terminal = law != "sto-lsmc"
        self._estimator = K.EST_STO if law in STO_LAWS else K.EST_DEM if law == "dem-ftsmc" else K.EST_NONE
        self.alpha = gains.alpha
        self.relaxation = relaxation
        self.g = gain_rows(gains, law, h, n)
        self.buf = np.zeros((K.ROWS, n))
        self.buf[K.LIMIT] = torque_limit
        self.limit = self.buf[K.LIMIT]
        b = self.buf
        # What one tick computed, per joint (n,): views into the buffer, overwritten each tick.
        self.out = SimpleNamespace(
            v=b[K.V],              # rad/s, the velocity the law used
            e1=b[K.E1],            # rad, x_r − q (eq. 6)
            e2=b[K.E2],            # rad/s, ẋ_r − v
            s=b[K.S],              # rad/s, sliding variable (eq. 21 / 33); zero for the baselines
            z2=b[K.Z2],            # rad/s, observer velocity estimate at the start of the tick
            z3=b[K.Z3],            # rad/s², disturbance estimate the law used (eq. 24)
            tau_cmd=b[K.TAU_CMD],  # N·m, law output
            tau=b[K.TAU],          # N·m, applied after saturation
            saturated=0,           # bit i set: joint i was clipped this tick
        )
        self.k = 0

    @classmethod
    def from_config(cls, cfg: Config, model: RobotModel, law: str | None = None, gains: str | None = None) -> "Controller":
        limit = cfg.robot.torque_limit if cfg.robot.torque_limit is not None else model.effort_limit
        return cls(model, law or cfg.controller.law, cfg.gains(gains), cfg.h, limit,
                   cfg.controller.velocity_source, cfg.controller.relaxation)

    @property
    def z2(self) -> np.ndarray:
        """Observer state ``z2`` (rad/s) now, i.e. for the next tick."""
        return self.buf[K.ZS2]

    @property
    def z3(self) -> np.ndarray:
        """Observer state ``z3`` (rad/s²) now."""
        return self.buf[K.ZS3]

    def reset(self, q0: np.ndarray, z2: np.ndarray | None = None, z3: np.ndarray | None = None) -> None:
        """Start at measured pose ``q0`` (rad) with observer state ``(z2, z3)`` (zero by default)."""
        limit = self.buf[K.LIMIT].copy()
        self.buf[:] = 0.0
        self.buf[K.LIMIT] = limit
        self.buf[K.QPREV] = q0
        if z2 is not None:
            self.buf[K.ZS2] = z2
        if z3 is not None:
            self.buf[K.ZS3] = z3
        self.k = 0

    def step(self, q: np.ndarray, v_meas: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray,
             a_ref: np.ndarray) -> np.ndarray:
        """One tick k: returns the applied torque ``τ(k)`` (N·m), fills :attr:`out`.

        ``q`` rad, ``v_meas`` rad/s (the drive's velocity-actual; ignored by the
        ``difference`` and ``observer`` sources), references in rad, rad/s, rad/s².
        """
        b, g, model, h = self.buf, self.g, self.model, self.h
        K.measure_velocity(b, q, v_meas, h, self.k, self._source)
        v = b[K.V]
        if self._sliding:
            K.sliding_mode_acceleration(b, g, q, q_ref, v_ref, a_ref, h, self.alpha, self.relaxation,
                                        self._terminal, self._estimator, self.k > 0)
            bits = K.torque_from_acceleration(b, model.mass_matrix(q), model.nle(q, v))
        elif self.law_name == "computed-torque":
            K.computed_torque_acceleration(b, g, q, q_ref, v_ref, a_ref)
            bits = K.torque_from_acceleration(b, model.mass_matrix(q), model.nle(q, v))
        else:
            bits = K.pd_gravity_torque(b, g, q, q_ref, v_ref, model.gravity(q))
        self.out.saturated = bits
        tau = b[K.TAU]
        if self._estimator != K.EST_NONE:
            # The estimator sees the torque actually applied (after saturation).
            drift = model.aba(q, b[K.X2], tau)
            if self._estimator == K.EST_STO:
                K.sto_update(b, g, drift, h)
            else:
                K.dem_store(b, a_ref, drift)
        self.k += 1
        return tau
