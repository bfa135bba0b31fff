"""Tick timing of a run read back from its log: ticks on time, gaps and what explains them, stalls.

One place for what ``stoftsmc demo`` prints and ``bench/loop_bench.py`` reports:

* on time: a tick executed with fresh feedback (no FLAG_STALE_FEEDBACK) that did not
  follow an overrun (no FLAG_OVERRUN), counted over every tick of the span, skipped
  ones included (a skipped tick is not on time);
* a gap: a tick index missing from the records. The loop skips ticks only after an
  overrun and flags the next record FLAG_OVERRUN, so every gap must end at such a
  record; ``unexplained_gaps`` counts those that do not (a lost record, a bug);
* stalls: spans of time (s) covered by skipped ticks or stale feedback, for the figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .log.schema import FLAG_OVERRUN, FLAG_STALE_FEEDBACK


@dataclass
class TickReport:
    span: int                 # ticks from the first record to the last, both included
    records: int
    skipped: int
    stale: int
    overrun: int
    on_time: int
    unexplained_gaps: int

    @property
    def on_time_pct(self) -> float:
        return 100.0 * self.on_time / max(self.span, 1)

    def line(self) -> str:
        return (f"ticks on time {self.on_time} of {self.span} ({self.on_time_pct:.2f} %); records {self.records}, "
                f"ticks skipped {self.skipped}, with stale feedback {self.stale}, overrun {self.overrun}; "
                f"gaps without an overrun flag: {self.unexplained_gaps}")


def tick_report(cycles) -> TickReport:
    """The counts above from a log's cycle columns (``tick``, ``flags``)."""
    tick, flags = np.asarray(cycles["tick"], dtype=np.int64), np.asarray(cycles["flags"])
    if len(tick) == 0:
        return TickReport(0, 0, 0, 0, 0, 0, 0)
    span = int(tick[-1] - tick[0]) + 1
    gap = np.diff(tick) > 1
    over = (flags & FLAG_OVERRUN) != 0
    stale = (flags & FLAG_STALE_FEEDBACK) != 0
    return TickReport(span=span, records=len(tick), skipped=span - len(tick), stale=int(stale.sum()),
                      overrun=int(over.sum()), on_time=span - len(not_on_time(cycles)),
                      unexplained_gaps=int((gap & ~over[1:]).sum()))


def not_on_time(cycles) -> np.ndarray:
    """Tick indices (sorted) of the span that were not on time: skipped, or recorded stale or after an overrun."""
    tick, flags = np.asarray(cycles["tick"], dtype=np.int64), np.asarray(cycles["flags"])
    if len(tick) == 0:
        return tick
    ran = np.zeros(int(tick[-1] - tick[0]) + 1, dtype=bool)
    ran[tick - tick[0]] = True
    flagged = tick[(flags & (FLAG_STALE_FEEDBACK | FLAG_OVERRUN)) != 0]
    return np.sort(np.concatenate([np.flatnonzero(~ran) + tick[0], flagged]))


def stall_spans(cycles, h: float) -> list[tuple[float, float]]:
    """(t0, t1) s: from the record before a gap to the one after it, and [t − h, t] of a stale tick; merged."""
    t, tick, flags = np.asarray(cycles["t"]), np.asarray(cycles["tick"]), np.asarray(cycles["flags"])
    spans = []
    for i in np.nonzero(np.diff(tick) > 1)[0]:
        spans.append((float(t[i]), float(t[i + 1])))
    for i in np.nonzero((flags & FLAG_STALE_FEEDBACK) != 0)[0]:
        spans.append((float(t[i]) - h, float(t[i])))
    spans.sort()
    merged: list[tuple[float, float]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1] + 1e-12:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged
