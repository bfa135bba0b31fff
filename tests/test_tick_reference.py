"""ControlTick.set_reference: a new reference takes over at a tick boundary (in-process, fake master).

Each record's ``q_ref``/``v_ref`` are compared with what the reference in force gives at that tick's
time k·h, so the test shows which reference each tick ran on.
"""

from __future__ import annotations

import numpy as np
import pytest

from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.safety import State
from tests.helpers.tick_rig import CFG, Q0, H, Rig


class Offset:
    """``q_ref = Q0 + offset`` at rest; ``during(t)`` is called inside ``sample`` (a tick in progress)."""

    def __init__(self, offset: float, during=None):
        self.q = Q0 + offset
        self.during = during
        self.calls: list[float] = []

    def sample(self, t, q, v, a):
        self.calls.append(t)
        if self.during is not None:
            self.during(t)
        q[:] = self.q
        v[:] = 0.0
        a[:] = 0.0


@pytest.fixture(scope="module")
def model():
    return RobotModel.of_robot(CFG.robot)


def _q_ref(rig: Rig, k: int) -> np.ndarray:
    (rec,) = [r for r in rig.records if int(r["tick"][0]) == k]
    return rec["q_ref"][0]


def test_a_reference_set_between_ticks_runs_from_the_next_tick(model):
    rig = Rig(model)
    case_i = rig.ref
    for k in range(10):
        assert rig.run(k) == State.RUN
    new = Offset(0.01)
    rig.tick.set_reference(new)
    for k in range(10, 15):
        assert rig.run(k) == State.RUN
    q, v, a = np.zeros(6), np.zeros(6), np.zeros(6)
    for k in range(10):
        case_i.sample(k * H, q, v, a)
        assert np.array_equal(_q_ref(rig, k), q), k
    for k in range(10, 15):
        assert np.array_equal(_q_ref(rig, k), Q0 + 0.01), k
    assert new.calls == [k * H for k in range(10, 15)]


def test_a_reference_set_during_a_tick_waits_for_the_next_one_and_the_last_set_wins(model):
    rig = Rig(model)
    last = Offset(0.02)
    skipped = Offset(0.03)

    def mid_tick(t):
        if abs(t - 3 * H) < 1e-12:       # another thread, while tick 3 samples its reference
            rig.tick.set_reference(skipped)
            rig.tick.set_reference(last)

    first = Offset(0.01, during=mid_tick)
    rig.tick.set_reference(first)
    for k in range(6):
        assert rig.run(k) == State.RUN
    assert [round(t / H) for t in first.calls] == [0, 1, 2, 3]      # tick 3 finished on it
    assert skipped.calls == []                                         # replaced before any tick took it
    assert [round(t / H) for t in last.calls] == [4, 5]
    assert np.array_equal(_q_ref(rig, 3), Q0 + 0.01) and np.array_equal(_q_ref(rig, 4), Q0 + 0.02)
