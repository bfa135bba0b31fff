"""One control tick: velocity source → law → saturation → estimator update.

:class:`Controller` is the single implementation the offline simulator, the
daemon and replay all call. It is pure: inputs are arrays, outputs are views
in :attr:`Controller.out`, state is the common buffer (rows :data:`.law_kernels.COMMON`) plus
the law's own rows (:attr:`.laws.law.Law.state`), both allocated here from those declarations;
no I/O, no clock. The tick builds no arrays of its own; what still allocates per tick is
pinocchio, which returns fresh arrays for ``M``, ``nle``, ``g`` and ``aba``
(the law's :meth:`~.laws.law.Law.step` calls them), and the Python floats and
ints of the calls. The arithmetic is in :mod:`.law_kernels`; the laws are the
table :data:`.laws.LAWS` (``controller.law``), one module each under
:mod:`.laws`: ``sto-ftsmc`` (eq. 12 + 21–24), ``sto-lsmc`` (eq. 12 + 33–34),
``dem-ftsmc`` (eq. 32 + 21–24), ``sto-ftsmc-dc`` and ``sto-lsmc-dc`` (the same on the
state predicted over the drive's actuation delay, docs/delay-compensation.md), ``pd-gravity`` and ``computed-torque`` (the
introduction's conventional baselines).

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
from typing import Any

import numpy as np

from stoftsmc_base.errors import ConfigError

from . import law_kernels as K
from .laws import Law, law_class, observer_laws
from .laws.gains import GainSet
from .state import Row, check_own, persistent_block

SOURCES = {"drive": K.SRC_DRIVE, "difference": K.SRC_DIFFERENCE, "observer": K.SRC_OBSERVER}
RATE_MASK_LOW = (1 << K.RATE_SHIFT) - 1   # the saturation bits of the output stage's result


RATED_TORQUE_RISE_S = 1e-3   # s: the default rate limit moves a drive's rated joint torque in this long


def torque_rate_limit(cfg: Any, n: int) -> np.ndarray:
    """N·m/s per joint: ``robot.torque_rate_limit``; unset, from the drives' ratings in ``bus.drives``:
    the rated joint torque ``rated_torque · gear_ratio · efficiency`` per :data:`RATED_TORQUE_RISE_S`
    (demo.yaml: 45.5 N·m per ms at the shoulder and elbow, 9.1 at the wrists); without a bus
    section (the offline simulator's paper plant, eq. 5, applies any torque at once) none (inf)."""
    r = cfg.robot.torque_rate_limit
    if r is not None:
        return np.broadcast_to(np.asarray(r, dtype=np.float64), (n,)).copy()
    if cfg.bus is None or len(cfg.bus.drives) != n:
        return np.full(n, np.inf)
    return np.array([d.rated_torque * d.gear_ratio * d.efficiency / RATED_TORQUE_RISE_S for d in cfg.bus.drives])


class Controller:
    """The configured law with its estimator, velocity source and torque limits."""

    def __init__(self, model: Any, law: str | type[Law], gains: GainSet, h: float, torque_limit: np.ndarray,
                 velocity_source: str = "drive", relaxation: float = 0.0, delay_ticks: int = 0,
                 torque_rate_limit: Any = np.inf, hold_after_s: float = np.inf):
        n = model.n
        cls = law_class(law) if isinstance(law, str) else law
        if velocity_source == "observer" and not cls.has_observer:
            raise ConfigError(f"controller.velocity_source: 'observer' needs an STO law "
                              f"({', '.join(observer_laws())}), not {cls.name}")
        missing = gains.missing_for(cls)
        if missing:
            raise ConfigError(f"gains.{gains.name}.{missing[0]}: required key is missing (law {cls.name} reads it)")
        self.model, self.law_name, self.h, self.n = model, cls.name, h, n
        self.velocity_source = velocity_source
        self._source = SOURCES[velocity_source]
        self.relaxation, self.delay_ticks = relaxation, delay_ticks
        self.buf = np.zeros((K.ROWS, n))
        #: the law's own rows (its ``state`` declaration); the persistent ones first
        self.own = np.zeros((len(cls.state), n))
        self._own_persistent = check_own(cls.name, cls.state, K.COMMON)
        self.buf[K.LIMIT] = torque_limit
        self.buf[K.RATE] = torque_rate_limit     # N·m/s; inf: none
        self.buf[K.HOLD_AFTER] = hold_after_s    # s without feedback, then the joint's torque is held
        self.limit = self.buf[K.LIMIT]
        self._fresh = np.zeros(n, dtype=np.bool_)   # the stale mask of a tick whose feedback all came
        self._q_law = np.zeros(n)                   # rad, the positions the law runs on (stale: predicted)
        self.law = cls(model, gains, h, self.buf, relaxation, delay_ticks, own=self.own)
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
            rate_limited=0,        # bit i set: joint i's torque change was cut to its rate limit
        )
        self._tau: np.ndarray = b[K.TAU]   # (a row of an ndarray is Any to mypy)
        self.k = 0

    @classmethod
    def from_config(cls, cfg: Any, model: Any, law: str | None = None, gains: str | None = None) -> Controller:
        """From a loaded :class:`stoftsmc_daemon.config.Config` (not imported: the core does not
        depend on the loader); ``law``/``gains`` override the config's."""
        limit = cfg.robot.torque_limit if cfg.robot.torque_limit is not None else model.effort_limit
        return cls(model, law or cfg.controller.law, cfg.gains(gains), cfg.h, limit,
                   cfg.controller.velocity_source, cfg.controller.relaxation,
                   int(cfg.controller.actuation_delay_ticks), torque_rate_limit(cfg, model.n),
                   cfg.safety.extrapolate_stale_s)

    @staticmethod
    def state_block(law: str | type[Law]) -> tuple[Row, ...]:
        """The rows that persist from tick to tick with ``law``: the common ones, then the law's
        (what a log carries at each file start)."""
        cls = law_class(law) if isinstance(law, str) else law
        check_own(cls.name, cls.state, K.COMMON)
        return persistent_block(K.COMMON, cls.state)

    def persistent(self) -> tuple[np.ndarray, np.ndarray]:
        """Views of the persistent rows, in :meth:`state_block` order: the common ones, the law's."""
        return self.buf[K.PERSISTENT], self.own[:self._own_persistent]

    @property
    def q_law(self) -> np.ndarray:
        """rad: the positions the last step ran on (a stale joint of an STO law: its prediction)."""
        return self._q_law

    @property
    def z2(self) -> np.ndarray:
        """Observer state ``z2`` (rad/s) now, i.e. for the next tick."""
        z2: np.ndarray = self.buf[K.ZS2]
        return z2

    @property
    def z3(self) -> np.ndarray:
        """Observer state ``z3`` (rad/s²) now."""
        z3: np.ndarray = self.buf[K.ZS3]
        return z3

    def reset(self, q0: np.ndarray, z2: np.ndarray | None = None, z3: np.ndarray | None = None) -> None:
        """Start at measured pose ``q0`` (rad) with observer state ``(z2, z3)`` (zero by default)."""
        limits = self.buf[K.LIMIT:K.HOLD_AFTER + 1].copy()
        self.buf[:] = 0.0
        self.buf[K.LIMIT:K.HOLD_AFTER + 1] = limits
        self.own[:] = 0.0
        self.buf[K.QPREV] = q0
        if z2 is not None:
            self.buf[K.ZS2] = z2
        if z3 is not None:
            self.buf[K.ZS3] = z3
        self.law.reset()
        self.k = 0

    def step(self, q: np.ndarray, v_meas: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray,
             a_ref: np.ndarray, periods: int = 1, stale: np.ndarray | None = None) -> np.ndarray:
        """One tick k: returns the applied torque ``τ(k)`` (N·m), fills :attr:`out`.

        ``q`` rad, ``v_meas`` rad/s (the drive's velocity-actual; ignored by the
        ``difference`` and ``observer`` sources), references in rad, rad/s, rad/s².
        ``periods``: control periods since the last step (1 + the ticks an overrun skipped; the
        drives held their torque through them). ``stale`` (n,) bool: joints whose feedback missed
        this tick (``q``, ``v_meas`` there are dead-reckoned / held, not measured). What each law
        does with them: its :attr:`~.laws.law.Law.on_gap` and :attr:`~.laws.law.Law.on_stale`.
        """
        b, law = self.buf, self.law
        if self.k == 0:
            # the drives hold the arm with its gravity torque at start: the rate limit's first reference
            b[K.TAUPREV] = self.model.gravity(q)
        q_law, predict = self._q_law, law.has_observer
        K.measure_velocity(b, q, v_meas, self.h, self.k, self._source, periods,
                           self._fresh if stale is None else stale, predict, q_law)
        if periods > 1 and self.k > 0:
            law.coast(q_law, periods - 1)
            K.after_coast(b, self._source, predict)
        bits = law.step(q_law, q_ref, v_ref, a_ref, self.k)
        self.out.saturated = bits & RATE_MASK_LOW
        self.out.rate_limited = bits >> K.RATE_SHIFT
        self.k += 1
        return self._tau
