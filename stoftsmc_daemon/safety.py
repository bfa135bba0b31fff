"""The daemon's safety state machine, as a pure class: per-tick inputs in, state and reason out.

States and what they mean physically::

    RUN       torque live, the law tracks the reference
    STOPPING  controlled stop (SIGTERM/SIGINT, duration), three phases:
              HOLD   the law holds the position where the stop began (zero velocity)
                     until every |e1| <= ``stop_hold_tolerance`` (or ``stop_hold_max_s``);
              BRAKE  the drives are told to leave Operation Enabled the controlled way
                     (:attr:`engage_brakes_now`, one tick): each closes its holding brake
                     and keeps the law's torque until the brake holds; ``brake_ticks``;
              RAMP   current ramps to zero over ``stop_ramp_s`` against closed brakes;
              then STOPPED
    STOPPED   current is zero; the daemon disables the drives and exits 0
    FAULT     current zeroed in the tick the fault was seen; quick stop (the drives
              close their brakes), disable, exit 1

Transitions: RUN -> STOPPING -> STOPPED on a stop request; RUN or STOPPING -> FAULT
on any of (checked in this order, the first one found is the reason):

* a drive sent no feedback for ``feedback_missing_ticks`` consecutive ticks,
* a drive's feedback came twice a tick in ``feedback_missing_ticks`` ticks with no tick of
  fresh single feedback between them (``fb.duplicate``: two devices answer as one joint, e.g.
  a duplicate node id; a stale tick neither counts nor resets),
* a drive's link is lost (``fb.alive`` False: CiA 402, heartbeat timeout or not Operational),
* a drive event of kind FAULT (CiA 402: an EMCY other than "error reset" 0x0000),
* a drive (that reported this tick) reports a fault state, or is not enabled (not
  checked once the BRAKE phase has begun: the drives leave Operation Enabled then),
* a non-finite number in the feedback (q, v),
* a joint outside its soft limits, a speed over its limit,
* ``overrun_ticks`` consecutive overruns,
* a non-finite torque out of the law (:meth:`check_output`).

It reads only the protocol-neutral :class:`~stoftsmc_drivers.master_base.Feedback` fields
(``missing``, ``alive``, ``duplicate``, ``enabled``, ``fault``, ``events``, ``q``, ``v``); the protocol's own
words for a state come from ``feedback.describe_state(j)``, asked only on a fault.

FAULT and STOPPED are final. The class does no I/O and reads no clock; the
loop calls :meth:`check_input` after collecting feedback (it clears
:attr:`changed`), :meth:`check_output` before writing and :meth:`ramp` for the
torque scale, and logs one event per new entry of :attr:`history`. Per-tick calls allocate nothing on the normal path
(the feedback checks are one compiled call, :mod:`.safety_kernels`); the reason text is built only on a transition.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from stoftsmc_base.config_schema import Number, Section

from . import safety_kernels as SK
from .dead_reckoning import EXTRAPOLATE_S


class SafetyConfig(Section):
    """The ``safety`` section."""

    feedback_missing_ticks: Number(1, integer=True) = 3   # fault after this many ticks without feedback
    overrun_ticks: Number(1, integer=True) = 50           # fault after this many consecutive overruns
    stop_ramp_s: Number(0) = 0.2                          # s, current ramp to zero on a controlled stop
    stop_hold_tolerance: Number(0, lo_open=True) = 1.0e-4   # rad, |e1| the stop's hold reaches before braking
    stop_hold_max_s: Number(0) = 0.5                      # s, brake after this long holding even if not reached
    # s: on a stale tick the law sees a joint's last sample moved on at its velocity for at most
    # this long, then held there (0: the last sample itself); see dead_reckoning.py
    extrapolate_stale_s: Number(0) = EXTRAPOLATE_S
    # refuse the motion at start-up when the drives' exchange (timed over 240 paced rounds before
    # enable and the brakes-release rounds) has its p99 above the feedback deadline: exit 1, arm held
    # and braked (see daemon.py)
    start_exchange_check: bool = True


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
    HEARTBEAT_LOST = 9    # a drive's liveness signal stopped or reports it not operational
    DUPLICATE = 10        # two devices answer as one drive


class Phase(IntEnum):
    """Phase of a controlled stop (``NONE`` outside STOPPING)."""

    NONE = 0
    HOLD = 1
    BRAKE = 2
    RAMP = 3


class Safety:
    """Per-tick checks over ``n`` joints.

    lower, upper: rad, soft position limits (n,). vmax: rad/s, speed limits (n,).
    missing_ticks: consecutive ticks without feedback that make a fault.
    overrun_ticks: consecutive overruns that make a fault.
    ramp_ticks: length of the controlled-stop current ramp, ticks (0 = stop at once).
    hold_tolerance: rad, |e1| of every joint that ends the stop's HOLD phase.
    hold_max_ticks: ticks, the HOLD phase's longest time. brake_ticks: the BRAKE phase's
    longest time, ticks (it ends earlier once every drive has left torque-on, i.e. its brake
    holds); 0 = no brakes, the stop ramps at once as without them.
    joint_names: for the reason texts (default ``joint 1`` ... ``joint n``).
    """

    def __init__(self, lower, upper, vmax, *, missing_ticks: int, overrun_ticks: int, ramp_ticks: int,
                 joint_names: list[str] | None = None, hold_tolerance: float = 1.0e-4, hold_max_ticks: int = 0,
                 brake_ticks: int = 0):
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
        self.hold_tolerance, self.hold_max_ticks = float(hold_tolerance), int(hold_max_ticks)
        self.brake_ticks = int(brake_ticks)
        self.phase = Phase.NONE
        self.phase_tick = -1          # tick the current phase began
        self.engage_brakes_now = False   # this tick begins BRAKE: the loop tells the drives (once)
        self.names = joint_names or [f"joint {i + 1}" for i in range(n)]
        self.state = State.RUN
        self.cause = Cause.NONE
        self.reason = ""
        self.changed = False        # a transition happened since the tick's check_input()
        self.since_tick = -1        # tick of the last transition
        self.history: list[tuple[int, State, Cause, str]] = []   # every transition, in order
        self.missing_count = np.zeros(n, dtype=np.int64)
        self.duplicate_count = np.zeros(n, dtype=np.int64)
        self._ramp_left = 0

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
        if self.ramp_ticks == 0 and self.brake_ticks == 0:
            return self._go(State.STOPPED, Cause.STOP_REQUEST, reason, tick)
        self.phase, self.phase_tick = Phase.HOLD, tick
        return self._go(State.STOPPING, Cause.STOP_REQUEST, reason, tick)

    def stop_now(self, reason: str, tick: int) -> State:
        """STOPPED at once, from RUN: a stop before any torque was commanded (a signal during start-up)."""
        if self.state != State.RUN:
            return self.state
        return self._go(State.STOPPED, Cause.STOP_REQUEST, reason, tick)

    @property
    def active(self) -> bool:
        """True while torque may be commanded (RUN or STOPPING)."""
        return self.state <= State.STOPPING

    # ------------------------------------------------------------------ per tick [RT]
    def check_input(self, tick: int, fb, consecutive_overruns: int) -> State:
        """Checks on one tick's feedback ``fb`` (a :class:`~stoftsmc_drivers.master_base.Feedback`); returns the state.

        ``changed`` says whether it moved. Uses fb.q rad, fb.v rad/s, fb.missing,
        fb.enabled, fb.fault (bool), all (n,), and fb.events (``len()``, ``[i]`` with
        ``is_fault``; ``str()`` for the text). Values of a missing drive are its last
        ones: position and speed are still checked, its reported state is not.
        """
        self.changed = False
        if not self.active:
            return self.state
        q, v, missing, events = fb.q, fb.v, fb.missing, fb.events
        r = SK.check_feedback(q, v, missing, fb.duplicate, fb.alive, fb.fault, fb.enabled, self.lower, self.upper,
                              self.vmax, self.missing_count, self.duplicate_count, self.missing_ticks,
                              self.phase < Phase.BRAKE)
        code, j = r >> 8, r & 0xFF
        if code and code < SK.BEFORE_EVENTS:
            return self._input_fault(code, j, fb, tick)
        for i in range(len(events)):
            e = events[i]
            if e.is_fault:
                return self.fault(Cause.DRIVE_FAULT, str(e), tick)
        if code:
            return self._input_fault(code, j, fb, tick)
        if consecutive_overruns >= self.overrun_ticks:
            return self.fault(Cause.OVERRUN, f"{consecutive_overruns} consecutive overruns "
                                             f"(limit safety.overrun_ticks = {self.overrun_ticks})", tick)
        return self.state

    def _input_fault(self, code: int, j: int, fb, tick: int) -> State:
        """[on a fault] The transition for :func:`.safety_kernels.check_feedback`'s ``code`` at joint ``j``."""
        name = self.names[j]
        if code == SK.MISSING:
            return self.fault(Cause.FEEDBACK_MISSING,
                              f"no feedback from {name} for {int(self.missing_count[j])} consecutive ticks", tick)
        if code == SK.DUPLICATE:
            return self.fault(Cause.DUPLICATE, f"{name}: its feedback came twice a tick in "
                                               f"{int(self.duplicate_count[j])} ticks in a row: two devices answer "
                                               f"as it (duplicate node id?)", tick)
        if code == SK.NOT_ALIVE:
            return self.fault(Cause.HEARTBEAT_LOST, f"{name} lost: {fb.describe_state(j)}", tick)
        if code == SK.FAULT_STATE:
            return self.fault(Cause.DRIVE_FAULT, f"{name} reports a fault: {fb.describe_state(j)}", tick)
        if code == SK.NOT_ENABLED:
            return self.fault(Cause.NOT_ENABLED, f"{name} left its enabled state: {fb.describe_state(j)}", tick)
        q, v = fb.q, fb.v
        if code == SK.NON_FINITE:
            return self.fault(Cause.NON_FINITE, f"non-finite feedback: q = {_fmt(q)} rad, v = {_fmt(v)} rad/s", tick)
        if code == SK.SOFT_LIMIT:
            return self.fault(Cause.SOFT_LIMIT, f"{name} at {float(q[j]):.4f} rad outside its soft limits "
                                                f"[{self.lower[j]:.4f}, {self.upper[j]:.4f}] rad", tick)
        return self.fault(Cause.OVERSPEED, f"{name} at {float(v[j]):.4f} rad/s over its speed limit "
                                           f"{self.vmax[j]:.4f} rad/s", tick)

    def check_output(self, tick: int, tau) -> State:
        """Check the law's torque (N·m, (n,)) before it is written; non-finite -> FAULT."""
        if self.active and not SK.finite(tau):
            return self.fault(Cause.NON_FINITE, f"non-finite torque from the law: tau = {_fmt(tau)} N·m", tick)
        return self.state

    def ramp(self, tick: int, error: float = 0.0, released: bool = False) -> float:
        """[RT] Torque scale for this tick: 1 in RUN, HOLD and BRAKE, (ramp_ticks - i) / ramp_ticks in RAMP, else 0.

        ``error``: rad, this tick's largest |e1| over the joints (ends HOLD). ``released``: no
        drive reports torque on (each left Operation Enabled, which it does once its brake
        holds): ends BRAKE, else ``brake_ticks`` does (a drive that does not say). Call once
        per tick after the checks; sets :attr:`engage_brakes_now` on BRAKE's first tick;
        the last STOPPING tick returns 0 and moves to STOPPED.
        """
        st = self.state
        self.engage_brakes_now = False
        if st == State.RUN:
            return 1.0
        if st != State.STOPPING:
            return 0.0
        ph = self.phase
        if ph == Phase.HOLD:
            if error > self.hold_tolerance and tick - self.phase_tick < self.hold_max_ticks:
                return 1.0
            if self.brake_ticks:
                self.phase, self.phase_tick = Phase.BRAKE, tick
                self.engage_brakes_now = True
                return 1.0
            ph = self.phase = Phase.RAMP
            self.phase_tick = tick
        if ph == Phase.BRAKE:
            if tick - self.phase_tick < self.brake_ticks and not (released and tick > self.phase_tick):
                return 1.0
            self.phase, self.phase_tick = Phase.RAMP, tick
        if self.ramp_ticks == 0:
            self._go(State.STOPPED, Cause.STOP_REQUEST, "controlled stop complete: brakes hold, current zero", tick)
            return 0.0
        self._ramp_left -= 1
        scale = self._ramp_left / self.ramp_ticks
        if self._ramp_left <= 0:
            self._go(State.STOPPED, Cause.STOP_REQUEST, "controlled stop complete: current ramped to zero", tick)
            self.phase = Phase.NONE
            return 0.0
        return scale


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(a):.4g}" for a in x) + "]"
