"""What every control law provides: a gains schema, its state and one ``step()``.

A law is a :class:`Law` subclass in its own module of this package, listed in
:data:`stoftsmc_daemon.control.laws.LAWS`. :class:`~..controller.Controller`
owns the common state buffer (rows :data:`..law_kernels.COMMON`) and allocates the law's own
state from its :attr:`Law.state` declaration, measures the velocity and calls :meth:`Law.step`;
the law writes ``TAU_CMD``/``TAU`` (and whatever rows it uses) and returns the saturation bits.
Config validation, the CLI choices, ``compare``, the run-config message, the log's controller
state and ``replay --check`` all read the table and the declarations, so a new law, new state
included, is one new module plus one line there.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from stoftsmc_base.config_schema import Section

from .. import law_kernels as K
from ..state import Row, check_own


class Law:
    """One control law bound to a controller's common state buffer ``buf`` (``(K.ROWS, n)``) and its
    own state ``own`` (``(len(state), n)``)."""

    name: ClassVar[str]                  # the config's controller.law
    #: "paper" (the paper's three controllers), "compensated" (the delay-compensated STO laws)
    #: or "baseline" (conventional): ``compare`` runs these groups; any other group is
    #: selectable but not compared by default.
    group: ClassVar[str] = "other"
    #: A compensated law: the paper law it builds on, which ``compare --seeds`` pairs it with
    #: (None: not paired with a paper law).
    compensates: ClassVar[str | None] = None
    #: The order p in h of the ultimate tracking-error bound ``|e1(∞)| = O(h^p)`` the paper proves
    #: for this law (``stoftsmc order`` sweeps the laws that declare one); None: none proven.
    error_order: ClassVar[float | None] = None
    #: The gain-set keys this law reads (``gains.<set>.<key>``), as fields of a Section whose
    #: types are the key's schema. Two laws reading the same key share its schema (and values).
    Gains: ClassVar[type[Section]]
    #: True if the law runs the STO, so ``velocity_source: observer`` can use its z2.
    has_observer: ClassVar[bool] = False
    #: The law's linear closed loop per joint (:class:`..delay.LinearLoop`), from which
    #: ``check-config`` computes the spectral radius with 0-2 ticks of actuation delay;
    #: None: not analysed (reported as such).
    linear: ClassVar[Any] = None
    #: What the law does when more than one period has elapsed since its last step (an overrun
    #: skipped ticks; the drives held their torque through them): one sentence, printed by
    #: ``bench/burst_table.py`` and required of every registered law (tests/test_law_registry.py).
    #: The mechanics: :class:`~..controller.Controller` sets the buffer's ``ELAPSED`` row
    #: (periods · h) and calls :meth:`coast` with the held periods before :meth:`step`; the output
    #: stage (``law_kernels.saturate``) scales the torque-rate limit by ``ELAPSED``.
    on_gap: ClassVar[str]
    #: What the law does on a joint whose feedback missed this tick (``STALE`` row = 1; its q is
    #: dead-reckoned and its velocity held, :mod:`stoftsmc_daemon.dead_reckoning`): one sentence.
    on_stale: ClassVar[str]
    #: The drive feedback (``bus.cia402.feedback``) the law works with: "dual" = link position
    #: (0x6064) + motor velocity through the gear (0x606C); "link" / "motor" = one encoder for both.
    #: A rigid-joint law reads position and velocity as one coordinate and takes any.
    feedback: ClassVar[tuple[str, ...]] = ("dual", "link", "motor")
    #: The law's own per-joint state rows (:class:`..state.Row`: name, unit, persists), in the order
    #: of its kernels' row constants: the controller allocates them as :attr:`own`. The persistent
    #: ones come first; they go with the log's controller state at each file start, by name, so
    #: replay can start a rotated series at any file.
    state: ClassVar[tuple[Row, ...]] = ()

    def __init__(self, model: Any, gains: Any, h: float, buf: np.ndarray, relaxation: float = 0.0,
                 delay_ticks: int = 0, own: np.ndarray | None = None):
        self.model, self.h, self.buf, self.n = model, h, buf, buf.shape[1]
        check_own(self.name, self.state, K.COMMON)
        #: the law's own state, rows :attr:`state` (the controller's array, or one of its own)
        self.own = np.zeros((len(self.state), self.n)) if own is None else own
        self.relaxation = relaxation
        self.delay_ticks = delay_ticks   # the drive's actuation delay (controller.actuation_delay_ticks)
        self.g = np.zeros((K.GROWS, self.n))   # this law's rows of the kernels' gain buffer
        # views made once, so the tick builds no new array objects of its own
        self._v, self._x2, self._tau = buf[K.V], buf[K.X2], buf[K.TAU]
        self.set_gains(gains)

    @classmethod
    def warm_up(cls) -> None:
        """Compile (or load) the kernels this law calls beyond :mod:`..law_kernels`, before a
        real-time loop starts (:func:`stoftsmc_daemon.control.warm_up_all` asks every law)."""

    def set_gains(self, gains: Any) -> None:
        """Fill :attr:`g` from a gain set (reads only the keys of :attr:`Gains`)."""

    def reset(self) -> None:
        """Start again; the controller has zeroed the common buffer and :attr:`own` already."""

    def coast(self, q: np.ndarray, periods: int) -> None:
        """Carry the law's estimator over ``periods`` periods without a sample (before :meth:`step`
        of a tick after skipped ones), with the torque the drives held; ``q`` is this tick's
        position, ``X2`` its velocity. Nothing by default (a law without an estimator)."""

    def step(self, q: np.ndarray, q_ref: np.ndarray, v_ref: np.ndarray, a_ref: np.ndarray, k: int) -> int:
        """Tick ``k``: fill ``E1``, ``E2``, ``TAU_CMD``, ``TAU`` (and S, Z3) of the buffer; return the
        output stage's bits (``law_kernels.saturate``: saturation, rate limit).

        ``V`` (the law's velocity), ``X2`` (the measured x2), ``STALE`` and ``ELAPSED`` are already
        filled. The torque must go through ``law_kernels.saturate`` (``torque_from_acceleration`` and
        ``pd_gravity_torque`` call it): the rate limit, the clip and ``TAUPREV`` are there.
        """
        raise NotImplementedError
