"""Where the drives' SDO set-up threads run: they start after the loop's real-time set-up."""

from __future__ import annotations

import pytest

from tests.helpers.realtime_main import helper_threads_under_a_realtime_main


@pytest.mark.parametrize("helper_priority", [1, 0])
def test_the_sdo_set_up_threads_run_where_the_helpers_do(helper_priority):
    """One thread per drive and one receiver, started by the loop's thread: they inherited its SCHED_FIFO 50
    and its pinned CPU; now each runs at realtime.helper_priority (0: SCHED_OTHER), off the loop's CPU."""
    r = helper_threads_under_a_realtime_main("sdo-setup", helper_priority)
    assert r["own"] == r["want_own"], r                       # joint 0's worker
    assert r["others"] == [r["want_own"], r["want_own"]], r   # joint 1's worker and the receiver
