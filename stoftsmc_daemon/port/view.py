"""[non-RT] What the port sees of the loop: a consistent copy of the last tick's record, the state, counters.

The loop writes two ints around each tick (:attr:`LoopView.begin` before, :attr:`end`
after: a sequence lock) and nothing else for the port; :meth:`snapshot` copies the
logger's record and keeps the copy only if no tick began meanwhile.
"""

from __future__ import annotations

import time

import numpy as np

from ..safety import State


class LoopView:
    def __init__(self, record, safety, law: str, gains: str, event):
        self.record, self.safety, self.law, self.gains = record, safety, law, gains
        self._event = event        # CycleLogger.event: takes its own lock (the loop's thread logs too)
        self.begin = -1            # tick being run (the loop's store before tick.run)
        self.end = -1              # last tick finished (its store after)
        self.ticker = None         # the loop's Ticker, once it started
        self.stop_request: str | None = None   # shutdown: the loop turns it into a controlled stop
        self.reset_request: str | None = None  # reset_faults in FAULT: the loop re-enables the drives
        self._last = None          # the last consistent record copy (record_copy)

    def running(self) -> bool:
        return self.safety.state == State.RUN and self.stop_request is None

    def event(self, level: str, kind: str, reason: str, tick: int, data: dict) -> None:
        self._event(level, kind, reason, tick, data=data)

    def record_copy(self):
        """A copy of the last finished tick's record (shape (1,)), or None before the first.

        While a tick is being written the copy is retried for a few ms; a tick longer than that
        (a slow or stalled loop: 40-100 ms in the systemd guest) gets the last consistent copy,
        a tick or more old, rather than none (the guest's state replies read tick -1 while it ran)."""
        for i in range(24):
            e = self.end
            if e < 0:
                return None
            rec = self.record.copy()
            if self.begin == e:
                self._last = rec          # one reference store: the port's and the live view's threads call this
                return rec
            # a tick is being written: let it finish. First only hand the GIL back (the loop is mid-tick
            # here when it waits for the GIL, e.g. after a socket call: it goes on at once), then sleep
            time.sleep(0.0 if i < 4 else 0.0002)
        return self._last

    def snapshot(self) -> dict | None:
        """The last finished tick's record as plain numbers, or None before the first."""
        rec = self.record_copy()
        if rec is None:
            return None
        r = rec[0]
        tk = self.ticker
        sf = self.safety
        fault = None if sf.state != State.FAULT else {"cause": sf.cause.name, "reason": sf.reason}
        return {"tick": int(r["tick"]), "t": float(r["t"]), "q": r["q"].tolist(), "v": r["v"].tolist(),
                "q_ref": r["q_ref"].tolist(), "v_ref": r["v_ref"].tolist(), "e1": r["e1"].tolist(),
                "tau": r["tau"].tolist(), "law": self.law, "gains": self.gains, "fault": fault,
                "state": sf.state.name, "stop_reason": sf.reason if sf.state != State.RUN else None,
                "timing": None if tk is None else {"ticks": tk.ticks, "overruns": tk.overruns, "missed": tk.missed,
                                                   "wake_late_ns": int(r["wake_late_ns"]),
                                                   "compute_ns": int(r["compute_ns"])},
                "flags": int(r["flags"]), "max_abs_e1": float(np.abs(r["e1"]).max())}
