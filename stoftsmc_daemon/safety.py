"""The daemon's safety state machine, as a pure class: per-tick inputs in, state and reason out.

States and what they mean physically::

    RUN       torque live, the law tracks the reference
    STOPPING  controlled stop (SIGTERM/SIGINT): hold position, current ramps to zero
              over ``stop_ramp_s``, then STOPPED
    STOPPED   current is zero; the daemon disables the drives and exits 0
    FAULT     current zeroed in the tick the fault was seen; quick stop, disable, exit 1

Transitions: RUN -> STOPPING -> STOPPED on a stop request; RUN or STOPPING -> FAULT
on any of (checked in this order, the first one found is the reason):

* a drive sent no feedback for ``feedback_missing_ticks`` consecutive ticks,
* a drive event of kind FAULT (CiA 402: an EMCY other than "error reset" 0x0000),
* a drive (that reported this tick) reports a fault state, or is not enabled,
* a non-finite number in the feedback (q, v),
* a joint outside its soft limits, a speed over its limit,
* ``overrun_ticks`` consecutive overruns,
* a non-finite torque out of the law (:meth:`check_output`).

It reads only the protocol-neutral :class:`~stoftsmc_drivers.base.Feedback` fields
(``missing``, ``enabled``, ``fault``, ``events``, ``q``, ``v``); the protocol's own
words for a state come from ``feedback.describe_state(j)``, asked only on a fault.

FAULT and STOPPED are final. The class does no I/O and reads no clock; the
loop calls :meth:`check_input` after collecting feedback (it clears
:attr:`changed`), :meth:`check_output` before writing and :meth:`ramp` for the
torque scale, and logs one event per new entry of :attr:`history`. Per-tick calls allocate nothing on the normal path;
the reason text is built only on a transition.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from .schema import Number, Section


class SafetyConfig(Section):
    """The ``safety`` section."""

    feedback_missing_ticks: Number(1, integer=True) = 3   # fault after this many ticks without feedback
    overrun_ticks: Number(1, integer=True) = 50           # fault after this many consecutive overruns
    stop_ramp_s: Number(0) = 0.2                          # s, current ramp to zero on a controlled stop


class State(IntEnum):
    RUN = 0
    STOPPING = 1
    STOPPED = 2
    FAULT = 3


class Cause(IntEnum):
    """Why the machine left RUN (``NONE`` while running)."""

    NONE = 0
    STOP_REQUEST = 1
    FEEDBACK_MISSING = 2
    DRIVE_FAULT = 3       # a drive reported a fault (event or state)
    NOT_ENABLED = 4
    NON_FINITE = 5
    SOFT_LIMIT = 6
    OVERSPEED = 7
    OVERRUN = 8


class Safety:
    """Per-tick checks over ``n`` joints.

    lower, upper: rad, soft position limits (n,). vmax: rad/s, speed limits (n,).
    missing_ticks: consecutive ticks without feedback that make a fault.
    overrun_ticks: consecutive overruns that make a fault.
    ramp_ticks: length of the controlled-stop current ramp, ticks (0 = stop at once).
    joint_names: for the reason texts (default ``joint 1`` ... ``joint n``).
    """

    def __init__(self, lower, upper, vmax, *, missing_ticks: int, overrun_ticks: int, ramp_ticks: int,
                 joint_names: list[str] | None = None):
        self.lower = np.array(lower, dtype=np.float64)
        self.upper = np.array(upper, dtype=np.float64)
        self.vmax = np.array(vmax, dtype=np.float64)
        self.n = n = len(self.lower)
        if not (len(self.upper) == n and len(self.vmax) == n):
            raise ValueError("Safety: lower, upper and vmax must have one entry per joint")
        if missing_ticks < 1 or overrun_ticks < 1 or ramp_ticks < 0:
            raise ValueError("Safety: missing_ticks, overrun_ticks >= 1 and ramp_ticks >= 0 expected")
        self.missing_ticks = int(missing_ticks)
        self.overrun_ticks = int(overrun_ticks)
        self.ramp_ticks = int(ramp_ticks)
        self.names = joint_names or [f"joint {i + 1}" for i in range(n)]
        self.state = State.RUN
        self.cause = Cause.NONE
        self.reason = ""
        self.changed = False        # a transition happened since the tick's check_input()
        self.since_tick = -1        # tick of the last transition
        self.history: list[tuple[int, State, Cause, str]] = []   # every transition, in order
        self.missing_count = np.zeros(n, dtype=np.int64)
        self._ramp_left = 0
        self._b1 = np.zeros(n, dtype=bool)
        self._b2 = np.zeros(n, dtype=bool)
        self._f = np.zeros(n)

    # ------------------------------------------------------------------ transitions
    def _go(self, state: State, cause: Cause, reason: str, tick: int) -> State:
        self.state, self.cause, self.reason = state, cause, reason
        self.changed = True
        self.since_tick = tick
        self.history.append((tick, state, cause, reason))
        return state

    def fault(self, cause: Cause, reason: str, tick: int) -> State:
        """Enter FAULT from any non-final state (also used by the loop for drive-layer errors)."""
        if self.state in (State.FAULT, State.STOPPED):
            return self.state
        return self._go(State.FAULT, cause, reason, tick)

    def request_stop(self, reason: str, tick: int) -> State:
        """Controlled stop (signal handler's request, acted on at the next tick). Ignored unless RUN."""
        if self.state != State.RUN:
            return self.state
        self._ramp_left = self.ramp_ticks
        if self.ramp_ticks == 0:
            return self._go(State.STOPPED, Cause.STOP_REQUEST, reason, tick)
        return self._go(State.STOPPING, Cause.STOP_REQUEST, reason, tick)

    @property
    def active(self) -> bool:
        """True while torque may be commanded (RUN or STOPPING)."""
        return self.state <= State.STOPPING

    # ------------------------------------------------------------------ per tick [RT]
    def check_input(self, tick: int, fb, consecutive_overruns: int) -> State:
        """Checks on one tick's feedback ``fb`` (a :class:`~stoftsmc_drivers.base.Feedback`); returns the state.

        ``changed`` says whether it moved. Uses fb.q rad, fb.v rad/s, fb.missing,
        fb.enabled, fb.fault (bool), all (n,), and fb.events (``len()``, ``[i]`` with
        ``is_fault``; ``str()`` for the text). Values of a missing drive are its last
        ones: position and speed are still checked, its reported state is not.
        """
        self.changed = False
        if not self.active:
            return self.state
        cnt, b1, b2 = self.missing_count, self._b1, self._b2
        # count = (count + 1) if missing else 0, in place
        q, v, missing, events = fb.q, fb.v, fb.missing, fb.events
        np.add(cnt, 1, out=cnt)
        np.multiply(cnt, missing, out=cnt)
        if cnt.max() >= self.missing_ticks:
            j = int(cnt.argmax())
            return self.fault(Cause.FEEDBACK_MISSING,
                              f"no feedback from {self.names[j]} for {int(cnt[j])} consecutive ticks", tick)
        for i in range(len(events)):
            e = events[i]
            if e.is_fault:
                return self.fault(Cause.DRIVE_FAULT, str(e), tick)
        np.logical_not(missing, out=b2)
        np.logical_and(fb.fault, b2, out=b1)
        if b1.any():
            j = int(b1.argmax())
            return self.fault(Cause.DRIVE_FAULT, f"{self.names[j]} reports a fault: {fb.describe_state(j)}", tick)
        np.logical_not(fb.enabled, out=b1)
        np.logical_and(b1, b2, out=b1)
        if b1.any():
            j = int(b1.argmax())
            return self.fault(Cause.NOT_ENABLED, f"{self.names[j]} left its enabled state: {fb.describe_state(j)}",
                              tick)
        if not math.isfinite(q.sum() + v.sum()):
            return self.fault(Cause.NON_FINITE, f"non-finite feedback: q = {_fmt(q)} rad, v = {_fmt(v)} rad/s", tick)
        np.less(q, self.lower, out=b1)
        np.greater(q, self.upper, out=b2)
        np.logical_or(b1, b2, out=b1)
        if b1.any():
            j = int(b1.argmax())
            return self.fault(Cause.SOFT_LIMIT, f"{self.names[j]} at {float(q[j]):.4f} rad outside its soft limits "
                                                f"[{self.lower[j]:.4f}, {self.upper[j]:.4f}] rad", tick)
        np.abs(v, out=self._f)
        np.greater(self._f, self.vmax, out=b1)
        if b1.any():
            j = int(b1.argmax())
            return self.fault(Cause.OVERSPEED, f"{self.names[j]} at {float(v[j]):.4f} rad/s over its speed limit "
                                               f"{self.vmax[j]:.4f} rad/s", tick)
        if consecutive_overruns >= self.overrun_ticks:
            return self.fault(Cause.OVERRUN, f"{consecutive_overruns} consecutive overruns "
                                             f"(limit safety.overrun_ticks = {self.overrun_ticks})", tick)
        return self.state

    def check_output(self, tick: int, tau) -> State:
        """Check the law's torque (N·m, (n,)) before it is written; non-finite -> FAULT."""
        if self.active and not math.isfinite(tau.sum()):
            return self.fault(Cause.NON_FINITE, f"non-finite torque from the law: tau = {_fmt(tau)} N·m", tick)
        return self.state

    def ramp(self, tick: int) -> float:
        """[RT] Torque scale for this tick: 1 in RUN, (ramp_ticks - i) / ramp_ticks in STOPPING, else 0.

        Call once per tick after the checks; the last STOPPING tick returns 0 and moves to STOPPED.
        """
        st = self.state
        if st == State.RUN:
            return 1.0
        if st != State.STOPPING:
            return 0.0
        self._ramp_left -= 1
        scale = self._ramp_left / self.ramp_ticks
        if self._ramp_left <= 0:
            self._go(State.STOPPED, Cause.STOP_REQUEST, "controlled stop complete: current ramped to zero", tick)
            return 0.0
        return scale


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(a):.4g}" for a in x) + "]"
