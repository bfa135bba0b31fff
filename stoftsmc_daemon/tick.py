"""One control tick as a unit: sync/collect → safety → law → ramp → write → record.

:class:`ControlTick` is everything the daemon does between waking up and going back
to sleep, for tick k::

    master.sync(periods); fb = master.collect(wake + budget)   # periods: 1 + ticks skipped before k
    safety.check_input(k, fb, overruns)                  # protocol-neutral fields only
    tau = ctrl.step(q, v, q_ref, v_ref, a_ref, periods, stale=fb.missing)   # RUN: reference at k·h; STOPPING: hold
    safety.check_output(k, tau); scale = safety.ramp(k, max|e1|)  # stop: hold, brake, tau · scale
    current = master.write(tau)                          # or zero_and_quick_stop() on a fault
    fill_record(...); commit()                           # one cycle record per executed tick

Record flags: FLAG_STALE_FEEDBACK when a drive's feedback missed this tick's deadline (the
law got its last complete sample moved on at that sample's velocity for at most
``extrapolate_s``, :mod:`.dead_reckoning`; a law with the STO runs on its own open-loop
prediction instead; the ``q`` recorded is the one the law ran on); FLAG_OVERRUN on
the first record after an overrun, i.e. right after the skipped ticks; FLAG_STOP_RAMP on
controlled-stop ramp ticks (tau = scaled law torque); FLAG_FAULT on the fault tick's record,
whose tau and current are zero: the fault zeroes the current in the same tick it is seen.
Bits FLAG_STALE_JOINT_SHIFT + j name the stale joints, so replay re-runs the law with the same
mask and the periods from the tick indices; the law's saturation (bits 0-5) and rate-limit bits
(FLAG_RATE_LIMITED_SHIFT + j) come from its output stage.

The tick owns no clock of its own beyond ``clock`` (``time.monotonic_ns``) for the
feedback and output time stamps, and no signals, start-up or shut-down (:mod:`.daemon`).
Every array it uses is allocated in ``__init__``; a call keeps no new object alive
(tests/test_tick.py runs 10,000 ticks under tracemalloc).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from stoftsmc_base.errors import DriveError

from .dead_reckoning import EXTRAPOLATE_S, dead_reckon
from .log.record import fill_record
from .log.schema import FLAG_FAULT, FLAG_OVERRUN, FLAG_STALE_FEEDBACK, FLAG_STALE_JOINT_SHIFT, FLAG_STOP_RAMP
from .safety import Cause, Safety, State

if TYPE_CHECKING:
    from stoftsmc_drivers.master_base import DriveMasterBase


class ControlTick:
    """One tick of ``ctrl`` on ``master`` against ``ref``, judged by ``safety``, logged into ``record``.

    master: a :class:`~stoftsmc_drivers.master_base.DriveMasterBase` (or the same five RT methods:
    sync, collect, write, zero_and_quick_stop, and ``feedback``). ctrl: a
    :class:`~.control.controller.Controller`. ref: a reference with ``sample(t, q, v, a)``.
    record: the logger's preallocated record (shape (1,)); commit: hands it to the log.
    h: s, tick period; budget_ns: feedback deadline after wake-up. copy_state: called after
    the record is filled, before commit (the compact log's controller-state copy), or None.
    extrapolate_s: s, how far a stale joint's last sample is moved on at its velocity at most.
    gains: the command port's :class:`~.port.handover.GainHandOver` (``take(k, running)`` at each
    tick's start: a ``set_gains`` switch takes effect at a tick boundary), or None.
    """

    def __init__(self, master: DriveMasterBase, ctrl, ref, safety: Safety, record, commit, *, h: float,
                 budget_ns: int, clock=time.monotonic_ns, copy_state=None, extrapolate_s: float = EXTRAPOLATE_S,
                 gains=None):
        self.master, self.ctrl, self.ref, self.safety = master, ctrl, ref, safety
        self.rec, self.commit = record, commit
        self.h, self.budget_ns, self.clock = h, int(budget_ns), clock
        self.copy_state = copy_state
        self.extrapolate_s = float(extrapolate_s)   # s, dead reckoning's horizon (safety.extrapolate_stale_s)
        n = ctrl.n
        self.q_ref, self.v_ref, self.a_ref = np.zeros(n), np.zeros(n), np.zeros(n)
        self.refs = (self.q_ref, self.v_ref, self.a_ref)
        # a stop before the first RUN tick (a signal during start-up) holds the reference's start
        ref.sample(0.0, self.q_ref, self.v_ref, self.a_ref)
        self._tau_out = np.zeros(n)
        self._zeros = np.zeros(n)
        self._abs = np.zeros(n)
        self._q = np.zeros(n)                        # the positions the law runs on (dead reckoning)
        self._q_fresh, self._v_fresh = np.zeros(n), np.zeros(n)
        self._k_fresh = np.full(n, -1, dtype=np.int64)
        self.t_out_ns = 0          # when this tick's setpoints were out (for the watchdog)
        self.sync_no = 0           # SYNCs sent so far, after this tick's sync()
        self._last_k = -1          # tick index of the last run (-1: none yet)
        self._pending = (0, ref)   # set_reference()'s (number, reference), one load for the tick
        self._taken = 0            # the number of the reference in force
        self.gains = gains         # the command port's GainHandOver (set_gains), or None

    def set_reference(self, ref) -> None:
        """Run on ``ref`` (``sample(t, q, v, a)`` at the tick's time k·h) from the next tick on.

        Applied at a tick boundary: a tick already running finishes on the reference it started
        with. Safe from one other thread: the pair is one attribute store, read once at the tick's
        start, and never cleared, so a reference set while a tick takes the previous one is not
        lost. The caller builds ``ref`` and makes it continuous with the motion in force (the port's
        :class:`~.port.handover.LiveReference` does for ``move_to`` and the others).
        """
        self._pending = (self._pending[0] + 1, ref)

    def run(self, k: int, timing) -> State:
        """[RT] Tick ``k``; ``timing`` is the :class:`~.loop.Ticker` (wake_ns, late_ns, last_overrun,
        consecutive_overruns). Returns the safety state after the tick."""
        number, ref = self._pending
        if number != self._taken:
            self._taken, self.ref = number, ref
        master, safety, ctrl, rec = self.master, self.safety, self.ctrl, self.rec
        if self.gains is not None:   # a gain switch posted: applied before this tick's law step, in RUN only
            self.gains.take(k, safety.state == State.RUN)
        clock = self.clock
        wake = timing.wake_ns
        fb = master.feedback
        # periods since the last SYNC: 1 + the ticks an overrun skipped (the SYNC counter says so)
        periods = 1 if self._last_k < 0 or k <= self._last_k else k - self._last_k
        k_prev, self._last_k = self._last_k, k
        try:
            master.sync(periods)
            fb = master.collect(wake + self.budget_ns)
        except DriveError as exc:
            safety.fault(Cause.FEEDBACK_MISSING, f"bus: {exc}", k)
        t_fb = clock()
        self.sync_no = fb.tick
        st = safety.check_input(k, fb, timing.consecutive_overruns)
        q = self._q
        stale = dead_reckon(k, self.h, self.extrapolate_s, fb.q, fb.v, fb.missing, fb.late, k_prev,
                            self._q_fresh, self._v_fresh, self._k_fresh, q)
        q_ref, v_ref, a_ref = self.refs
        stepped = overridden = False
        tau = current = self._zeros
        if st != State.FAULT:
            if st == State.RUN:
                self.ref.sample(k * self.h, q_ref, v_ref, a_ref)
            else:
                v_ref[:] = 0.0   # STOPPING: hold the last reference position, at rest
                a_ref[:] = 0.0
            # periods: the law's estimator is carried over the held ones; stale: no correction there
            tau = ctrl.step(q, fb.v, q_ref, v_ref, a_ref, periods, fb.missing)
            stepped = True
            st = safety.check_output(k, tau)
        if st != State.FAULT:
            # the stop's HOLD phase ends once every joint is within tolerance of where it stopped
            err = float(np.abs(np.subtract(q_ref, q, out=self._abs), out=self._abs).max()) \
                if st == State.STOPPING else 0.0
            scale = safety.ramp(k, err, not fb.enabled.any())
            if safety.engage_brakes_now:
                master.engage_brakes()   # the drives close their brakes, keep this torque until they hold
            if scale != 1.0:
                np.multiply(tau, scale, out=self._tau_out)
                tau = self._tau_out
                overridden = True
            try:
                current = master.write(tau)
            except DriveError as exc:
                st = safety.fault(Cause.FEEDBACK_MISSING, f"bus: {exc}", k)
        if st == State.FAULT:
            # Zero current to every drive in this same tick, before anything else.
            try:
                master.zero_and_quick_stop()
            except DriveError:
                pass
            current = tau = self._zeros
            overridden = True
        t_out = clock()
        fill_record(rec, k, self.h, ctrl.q_law if stepped else q, self.refs, ctrl.out, current=current,
                    flags_extra=((FLAG_STALE_FEEDBACK | stale << FLAG_STALE_JOINT_SHIFT) if stale else 0)
                    | (FLAG_OVERRUN if timing.last_overrun else 0), q_motor=fb.q_motor)
        if overridden:
            rec["tau"] = tau            # ramped or zeroed: log what was applied
            if st != State.FAULT:
                rec["flags"] = int(rec["flags"][0]) | FLAG_STOP_RAMP
        if st == State.FAULT:
            rec["flags"] = int(rec["flags"][0]) | FLAG_FAULT
            if not stepped:             # the law did not run: fresh e1, no law output
                rec["e1"] = q_ref - q
                rec["tau_cmd"] = 0.0
        rec["wake_late_ns"] = timing.late_ns
        rec["compute_ns"] = t_out - wake
        rec["latency_ns"] = t_out - t_fb
        if self.copy_state is not None:
            self.copy_state()
        self.commit()
        self.t_out_ns = t_out
        return safety.state          # STOPPED right after the ramp's last (zero-torque) tick
