"""The CiA 402 power state machine [non-RT]: SYNC/RPDO rounds stepping every drive to a target state."""

from __future__ import annotations

import time

import numpy as np

from stoftsmc_base.errors import DriveError, FaultLatched

from . import frames as c
from .rt_exchange import RtExchange
from .state_text import StateText

_CONTROL_POLL_S = 0.05     # s, upper bound of one enable()/disable() round


class PowerStates(RtExchange, StateText):
    def _drive_states(self, target: c.State, accept: tuple[c.State, ...], timeout: float, verb: str,
                      reset_faults: bool = True) -> None:
        fb = self.feedback
        t_end = time.monotonic() + timeout
        poll_ns = int(max(10 * self.h, _CONTROL_POLL_S) * 1e9)
        while True:
            self.sync()
            self.collect(time.monotonic_ns() + poll_ns)
            states = [None if fb.missing[j] or not self._sw_seen[j] else c.state_of(int(self.statusword[j]))
                      for j in range(self.n)]
            if all(s in accept for s in states):
                return
            enabling = target == c.State.OPERATION_ENABLED
            for j in range(self.n):
                assert fb.alive is not None                   # Feedback.__post_init__ sets it
                if enabling and not fb.alive[j]:
                    raise DriveError(f"{verb}: {self._where[j]}: {self.heartbeats.describe(j)}")
                if enabling and not reset_faults and states[j] in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE):
                    raise FaultLatched(f"{self._describe(j, states[j])}: faults latch, not reset without "
                                       f"--reset-faults")
            if time.monotonic() > t_end:
                j = next(j for j, s in enumerate(states) if s not in accept)
                raise DriveError(f"{verb}: {self._describe(j, states[j])}")
            for j, s in enumerate(states):
                # no statusword yet (state None): the first step (shutdown) changes the state, so the drive sends one
                if not fb.missing[j]:
                    self._cw[j] = c.next_controlword(s, self._cw[j], target)
                    if not reset_faults and s in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE):
                        self._cw[j] = c.Cw.DISABLE_VOLTAGE    # no fault-reset edge unless asked
            self._send_rpdos(self._hold_permille)

    def enable(self, timeout: float = 2.0, *, reset_faults: bool = False, hold: np.ndarray | None = None) -> None:
        """[non-RT] Step every drive to Operation Enabled, commanding ``hold`` (N·m, (n,); default zero).

        Faults latch: a drive in Fault raises :class:`FaultLatched` (naming it and
        its last EMCY) unless ``reset_faults``, which sends the fault-reset edge.
        ``hold`` is the torque the drives apply from the moment they are enabled,
        before their automatic brake control releases the brake (the pose's
        gravity torque, so the arm does not drop). Runs SYNC/RPDO rounds; raises
        DriveError naming the first drive not there after ``timeout`` s, with its
        state, statusword and last EMCY, or a drive whose heartbeat is lost.
        """
        self._need_open()
        if hold is None:
            self._hold_permille[:] = 0.0
        else:
            self._to_permille(np.asarray(hold, dtype=np.float64), self._hold_permille)
        try:
            self._drive_states(c.State.OPERATION_ENABLED, (c.State.OPERATION_ENABLED,), timeout, "enable",
                               reset_faults)
        finally:
            self._hold_permille[:] = 0.0
        for j in range(self.n):
            self._cw[j] = c.Cw.ENABLE_OPERATION

    def disable(self, timeout: float = 2.0) -> None:
        """[non-RT] Disable voltage on every drive until each reports Switch On Disabled (or Fault)."""
        self._need_open()
        for j in range(self.n):
            self._cw[j] = c.Cw.DISABLE_VOLTAGE
        self._drive_states(c.State.SWITCH_ON_DISABLED,
                           (c.State.SWITCH_ON_DISABLED, c.State.NOT_READY_TO_SWITCH_ON, c.State.FAULT),
                           timeout, "disable", reset_faults=False)
