"""The helper threads' duty cap on an injected clock (a quarter of 20 ms unless said): a thread that works
past its budget is made to sleep, for as long as keeps its share; under the budget it never sleeps. No wall
clock."""

from __future__ import annotations

import pytest

from stoftsmc_base.duty import SHARE, WINDOW_NS, DutyCap

MS = 1_000_000


class Thread:
    """A thread's wall clock and CPU clock (ns); sleeping advances the wall clock only."""

    def __init__(self):
        self.wall = self.cpu = 0
        self.slept: list[float] = []

    def work(self, ns: int) -> None:
        self.wall += ns
        self.cpu += ns

    def idle(self, ns: int) -> None:
        self.wall += ns

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.wall += round(s * 1e9)

    def cap(self, share: float = 0.25, window_ns: int = 20 * MS) -> DutyCap:
        return DutyCap(share, window_ns, clock=lambda: self.wall, cpu=lambda: self.cpu, sleep=self.sleep)


def test_the_defaults_are_a_quarter_of_1_s():
    assert (SHARE, WINDOW_NS, DutyCap().budget_ns) == (0.25, 1000 * MS, 250 * MS)


def test_under_its_budget_a_thread_never_sleeps():
    t = Thread()
    cap = t.cap()
    cap.check()                       # the first window starts
    for _ in range(100):              # 4 ms of work in each 20 ms: 20 %
        t.work(1 * MS)
        cap.check()
        t.idle(4 * MS)
        cap.check()
    assert t.slept == [] and cap.throttled == 0


def test_past_its_budget_a_thread_sleeps_until_its_time_is_its_share():
    t = Thread()
    cap = t.cap()
    cap.check()
    t.work(3 * MS)
    cap.check()
    assert t.slept == []              # 3 ms of a 5 ms budget
    t.idle(1 * MS)
    t.work(3 * MS)                    # 6 ms used after 7 ms: past the budget
    cap.check()
    assert t.slept == [pytest.approx(6 * MS / 0.25 / 1e9 - 7 * MS / 1e9)]   # 17 ms: 6 of 24 ms is 25 %
    assert (cap.throttled, cap.slept_ns) == (1, 17 * MS)
    t.work(4 * MS)                    # a new window began after the sleep: 4 ms is under its budget
    cap.check()
    assert len(t.slept) == 1


def test_one_long_step_past_the_budget_is_paid_back_in_full():
    t = Thread()
    cap = t.cap()
    cap.check()
    t.work(15 * MS)                   # one step between two checks, three budgets long
    cap.check()
    assert t.slept == [pytest.approx(0.045)]   # 15 ms of 60 ms


def test_a_flooded_thread_keeps_its_share_of_the_cpu():
    """Busy all the time, checking every 0.3 ms: over 10 s its CPU time is a quarter of the time passed,
    and no window holds more than its budget plus one step."""
    t = Thread()
    cap = t.cap()
    cap.check()
    step, worst, window_cpu = 300_000, 0, 0
    while t.wall < 10_000 * MS:
        t.work(step)
        n = len(t.slept)
        cap.check()
        if len(t.slept) > n:          # a window ended in a sleep: the CPU time it held
            worst = max(worst, t.cpu - window_cpu)
            window_cpu = t.cpu
    assert cap.throttled > 100
    assert 0.24 <= t.cpu / t.wall <= 0.25 + step / (20 * MS)
    assert worst <= cap.budget_ns + step


def test_a_window_under_budget_ends_and_the_next_one_counts_afresh():
    t = Thread()
    cap = t.cap()
    cap.check()
    t.work(4 * MS)
    t.idle(16 * MS)
    cap.check()                       # 20 ms passed: a new window
    t.work(4 * MS)
    cap.check()                       # 8 ms since the first window began, but only 4 in this one
    assert t.slept == []


@pytest.mark.parametrize("share, window_ns, message", [
    (0.0, WINDOW_NS, "share: expected 0 < share <= 1, got 0.0"),
    (1.5, WINDOW_NS, "share: expected 0 < share <= 1, got 1.5"),
    (0.25, 0, "window_ns: expected > 0, got 0"),
])
def test_a_cap_needs_a_share_and_a_window(share, window_ns, message):
    with pytest.raises(ValueError) as err:
        DutyCap(share, window_ns)
    assert str(err.value) == message
