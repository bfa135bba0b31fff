"""Tick timing read back from a log's columns: on time, skipped, stale, gaps (hand-built records)."""

from __future__ import annotations

import numpy as np

from stoftsmc_daemon.log.schema import FLAG_OVERRUN, FLAG_STALE_FEEDBACK
from stoftsmc_daemon.tick_report import not_on_time, tick_report


def _cycles(ticks, flags):
    return {"tick": np.array(ticks, dtype=np.int64), "flags": np.array(flags, dtype=np.int64)}


def test_skipped_stale_and_after_overrun_ticks_are_not_on_time_and_the_rest_are():
    # 10..17: 12 stale, 13 and 14 skipped, 15 the record after the overrun, 17 stale
    c = _cycles([10, 11, 12, 15, 16, 17], [0, 0, FLAG_STALE_FEEDBACK, FLAG_OVERRUN, 0, FLAG_STALE_FEEDBACK])
    assert not_on_time(c).tolist() == [12, 13, 14, 15, 17]
    rep = tick_report(c)
    assert (rep.span, rep.records, rep.skipped, rep.stale, rep.overrun, rep.on_time, rep.unexplained_gaps) == \
        (8, 6, 2, 2, 1, 3, 0)
    assert rep.line().startswith("ticks on time 3 of 8 (37.50 %)")


def test_a_gap_without_an_overrun_flag_is_counted_unexplained():
    rep = tick_report(_cycles([0, 1, 4], [0, 0, 0]))
    assert rep.unexplained_gaps == 1 and rep.skipped == 2 and rep.on_time == 3
    assert not_on_time(_cycles([], [])).tolist() == []
