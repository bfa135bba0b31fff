"""The command port's real-time boundary, in process: motions, the planner and the single-slot hand-over.

A thread plays the loop (``LiveReference.sample`` once per ``H``, as ControlTick calls it at the
start of a RUN tick) and records every q_ref, v_ref, a_ref; the assertions are on that record:
continuity at each hand-over, limits, the deadman, the target reached.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from ruckig import InputParameter, Ruckig, Trajectory

from stoftsmc_daemon.port import motion as M
from stoftsmc_daemon.port.commander import Commander
from stoftsmc_daemon.port.handover import LiveReference
from stoftsmc_daemon.port.planner import PlanError, Planner
from stoftsmc_daemon.port.protocol import OUTSIDE_LIMITS
from stoftsmc_daemon.reference.kinds import Hold, TimedWaypoints

N, H = 6, 0.001
VMAX, AMAX, JMAX = 1.0, 2.0, 20.0
NAMES = [f"joint{i + 1}" for i in range(N)]


def planner() -> Planner:
    return Planner(-np.pi * np.ones(N), np.pi * np.ones(N), VMAX * np.ones(N), AMAX * np.ones(N),
                   JMAX * np.ones(N), NAMES, H)


class FakeLoop:
    """Samples ``ref`` at tick k every H of wall-clock time in its own thread; keeps every sample."""

    def __init__(self, ref: LiveReference, ticks: int):
        self.ref, self.ticks = ref, ticks
        self.q, self.v, self.a = (np.zeros((ticks, N)) for _ in range(3))
        self.k = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        t0 = time.monotonic()
        for k in range(self.ticks):
            self.ref.sample(k * H, self.q[k], self.v[k], self.a[k])
            self.k = k
            time.sleep(max(0.0, t0 + (k + 1) * H - time.monotonic()))

    def __enter__(self):
        self.thread.start()
        while self.ref.k < 0:
            time.sleep(0.0005)
        return self

    def __exit__(self, *exc):
        self.thread.join()


def _ruckig_traj(start, target):
    otg, inp, tr = Ruckig(N), InputParameter(N), Trajectory(N)
    inp.current_position, inp.current_velocity, inp.current_acceleration = (list(x) for x in start)
    inp.target_position = list(target)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [VMAX] * N, [AMAX] * N, [JMAX] * N
    otg.calculate(inp, tr)
    return tr


def test_ruckig_pieces_match_ruckig_at_time():
    start = (np.zeros(N), np.array([1.5, -0.3, 0, 0, 0.9, 0]), np.array([0.1, 0, -1, 0, 0, 0]))  # v over VMAX: brake
    target = np.array([1.0, 0.5, -0.2, 0.3, 0.0, 0.1])
    tr = _ruckig_traj(start, target)
    m = M.from_ruckig(tr, "move_to")
    assert m.duration == tr.duration
    for t in np.linspace(0.0, tr.duration, 501):
        p, v, a = tr.at_time(t)
        q2, v2, a2 = m.state(t)
        np.testing.assert_allclose(q2, p, atol=1e-12)
        np.testing.assert_allclose(v2, v, atol=1e-12)
        np.testing.assert_allclose(a2, a, atol=1e-11)
    q, v, a = m.state(tr.duration + 3.0)        # after the end: holds the target at rest
    np.testing.assert_allclose(q, target, atol=1e-12)
    assert np.abs(v).max() < 1e-12 and np.abs(a).max() == 0.0


def test_follow_at_rest_is_the_trajectory_files_quintic():
    pts = [{"t": 1.5, "q": [0.3, -0.2, 0.1, 0, 0.2, -0.1]}, {"t": 4.0, "q": [0.0] * N}]
    m = planner().follow((np.zeros(N), np.zeros(N), np.zeros(N)), pts)
    tw = TimedWaypoints(np.zeros(N), [1.5, 4.0], [p["q"] for p in pts])
    ts = np.arange(0.0, 4.5, H)
    qs, vs, acs = tw.table(ts)
    for i in range(0, len(ts), 7):
        q, v, a = m.state(ts[i])
        np.testing.assert_allclose(q, qs[i], atol=1e-13)
        np.testing.assert_allclose(v, vs[i], atol=1e-13)
        np.testing.assert_allclose(a, acs[i], atol=1e-12)


@pytest.mark.parametrize("call, text", [
    (lambda p, s: p.move_to(s, np.array([3.5, 0, 0, 0, 0, 0])),
     "q[0] (joint1): 3.5 rad is outside the joint limits [-3.14159, 3.14159] rad"),
    (lambda p, s: p.move_to(s, np.zeros(N), {"jerk": [20, 20, 25, 20, 20, 20]}),
     "limits.jerk[2] (joint3): 25 is above the configured maximum 20 (control.max_jerk)"),
    (lambda p, s: p.move_to(s, np.zeros(N), {"velocity": 0}),
     "limits.velocity[0] (joint1): expected > 0, got 0"),
    (lambda p, s: p.follow(s, [{"t": 1.0, "q": [0.1] * N}, {"t": 0.5, "q": [0.0] * N}]),
     "points[1].t: 0.5 s is not after points[0].t (1 s)"),
    (lambda p, s: p.follow(s, [{"t": 0.0, "q": [0.1] * N}]), "points[0].t: 0 s is not after the motion's start (0)"),
    (lambda p, s: p.follow(s, [{"t": 3.0, "q": [3.0] * N}]),
     "follow: joint 1 (joint1) would be over the velocity limit"),
    (lambda p, s: p.follow(s, [{"t": 1.0, "q": [0.4] * N}]),
     "follow: joint 1 (joint1) would be over the jerk limit at t = 0.0000 s (24 against 20)"),
    (lambda p, s: p.stream(s, np.zeros(N), np.array([0, 0, 0, 0, 1.5, 0]), 0.1),
     "v[4] (joint5): 1.5 rad/s is above the configured maximum 1 (control.max_velocity)"),
])
def test_refusals_name_the_joint_and_the_limit(call, text):
    with pytest.raises(PlanError) as err:
        call(planner(), (np.zeros(N), np.zeros(N), np.zeros(N)))
    assert err.value.code == OUTSIDE_LIMITS
    assert text in err.value.message


def _assert_smooth(loop: FakeLoop, upto: int):
    """No step in q, v or a: per tick, |Δa| within one tick of the jerk limit, Δv and Δq as they imply."""
    q, v, a = loop.q[:upto], loop.v[:upto], loop.a[:upto]
    da = np.abs(np.diff(a, axis=0)).max()
    dv = np.abs(np.diff(v, axis=0)).max()
    dq = np.abs(np.diff(q, axis=0)).max()
    assert da <= JMAX * H * (1 + 1e-6), f"acceleration step {da} > {JMAX * H}"
    assert dv <= AMAX * H * (1 + 1e-6) + 1e-12
    assert dq <= VMAX * H * (1 + 1e-6) + 1e-12
    assert np.abs(v).max() <= VMAX * (1 + 1e-9) and np.abs(a).max() <= AMAX * (1 + 1e-9)


def test_move_to_reaches_and_holds_and_a_replacement_mid_follow_is_continuous():
    ref = LiveReference(Hold(np.zeros(N)), H)
    cmd, pl = Commander(ref, lambda: True), planner()
    with FakeLoop(ref, 3000) as loop:
        f = cmd.start(lambda s: pl.follow(s, [{"t": 1.2, "q": [0.4, -0.4, 0.3, 0.2, -0.2, 0.1]},
                                             {"t": 2.4, "q": [0.0] * N}]))
        while ref.k < f.k_start + 500:           # mid-follow: moving, accelerating
            time.sleep(0.001)
        target = np.array([-0.3, 0.2, 0.1, -0.1, 0.3, 0.0])
        m = cmd.start(lambda s: pl.move_to(s, target))
        assert m.k_start - f.k_start >= 500 and ref.slot.taken == m.motion_id and ref.slot.taken_tick == m.k_start
        assert cmd.last_round_trip_ticks <= 64
        assert np.abs(loop.v[m.k_start - 1]).max() > 0.05      # it was really moving when replaced
    _assert_smooth(loop, loop.ticks)
    assert m.done_at() < loop.ticks - 100
    np.testing.assert_allclose(loop.q[m.done_at():], np.broadcast_to(target, loop.q[m.done_at():].shape),
                               atol=np.deg2rad(0.01) / 100)
    assert np.abs(loop.v[m.done_at():]).max() < 1e-12


def test_stream_deadman_decelerates_and_holds():
    ref = LiveReference(Hold(np.zeros(N)), H)
    cmd, pl = Commander(ref, lambda: True), planner()
    timeout = 0.1
    with FakeLoop(ref, 2500) as loop:
        last = None
        for i in range(30):                     # 100 Hz setpoints moving joint 1 at 0.5 rad/s
            v = np.array([0.5, 0, 0, 0, 0, 0])
            q_target = np.array([0.5 * 0.01 * (i + 1), 0, 0, 0, 0, 0])
            last = cmd.start(lambda s, q=q_target, v=v: pl.stream(s, q, v, timeout))
            time.sleep(0.01)
        assert last is not None
    _assert_smooth(loop, loop.ticks)
    # no setpoint after the last: at rest within the timeout plus the deceleration from the state at the
    # deadman (time-optimal bound: take |a| to 0, then |v| (plus what |a| added) down at AMAX, jerk phases)
    kd = last.k_start + round(timeout / H)
    vd, ad = np.abs(loop.v[kd]).max(), np.abs(loop.a[kd]).max()
    decel = ad / JMAX + (vd + ad * ad / (2 * JMAX)) / AMAX + AMAX / JMAX
    rest = kd + int(np.ceil(decel / H)) + 1
    assert rest < loop.ticks
    assert np.abs(loop.v[rest:]).max() < 1e-9
    assert np.ptp(loop.q[rest:], axis=0).max() < 1e-12
    assert abs(loop.v[kd, 0]) > 0.05               # still moving when the deadman fires
    assert loop.q[-1, 0] > 0.01


def test_hand_over_refused_when_its_tick_was_skipped_then_replanned():
    ref = LiveReference(Hold(np.zeros(N)), H)
    q, v, a = np.zeros(N), np.zeros(N), np.zeros(N)
    ref.sample(0.0, q, v, a)
    m = M.constant(np.ones(N)).started(7, 3, H)
    ref.slot.post(m)
    ref.sample(2 * H, q, v, a)                  # before k_start: waits
    assert ref.slot.taken == 0 and ref.slot.refused == 0 and ref.active is None
    ref.sample(5 * H, q, v, a)                  # tick 3 skipped (overrun): refused, the old reference goes on
    assert ref.slot.refused == 7 and ref.active is None and np.all(q == 0.0)
    m2 = M.constant(np.ones(N)).started(8, 6, H)
    ref.slot.post(m2)
    ref.sample(6 * H, q, v, a)
    assert ref.slot.taken == 8 and ref.slot.taken_tick == 6 and np.all(q == 1.0)


def test_sample_keeps_no_object_alive():
    import tracemalloc

    ref = LiveReference(Hold(np.zeros(N)), H)
    q, v, a = np.zeros(N), np.zeros(N), np.zeros(N)
    m = planner().move_to((np.zeros(N), np.zeros(N), np.zeros(N)), np.full(N, 0.2)).started(1, 10, H)
    ref.slot.post(m)
    for k in range(100):
        ref.sample(k * H, q, v, a)
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    for k in range(100, 5100):
        ref.sample(k * H, q, v, a)
    grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(snap0, "filename") if s.size_diff > 0)
    tracemalloc.stop()
    assert grown < 2048, grown
