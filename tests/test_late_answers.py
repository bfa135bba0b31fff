"""A drive's answer that comes one SYNC late, against a far side scripted frame by frame.

No simulated drive: the CiA 402 master alone on python-can ``virtual`` channels, and a test bus that
sends each TPDO1 (COB-ID 0x180 + node, CiA 301 Table 71; position 0x6064 and velocity 0x606C as two
little-endian int32, CiA 402) when the test says, after the master's sync() and before its collect().
A TPDO carries no SYNC counter: the master can tell a late answer only by its place in the exchange,
and only for OWED_TICKS ticks after the miss.
"""

from __future__ import annotations

import struct

import can
import numpy as np
import pytest

from stoftsmc_drivers.cia402.rt_exchange import OWED_TICKS
from stoftsmc_drivers.cia402.sdo_setup import dual_encoder
from stoftsmc_drivers.master import DriveMaster
from tests.helpers.drive_rig import make_config

DEADLINE_S = 0.05       # s, each collect(); nothing is timed, a missing answer just ends it
# frames in one answer: config/ur5.yaml's drives are dual-encoder (bus.cia402.feedback dual: TPDO1 + TPDO3)
PER_ANSWER = 1 + int(dual_encoder(make_config("virtual", ("a", "b")).bus))


@pytest.fixture
def rig(tmp_path):
    chans = (f"late0-{tmp_path.name}", f"late1-{tmp_path.name}")
    cfg = make_config("virtual", chans)
    m = DriveMaster(cfg.bus, cfg.h)
    m.open()
    far = {name: can.Bus(interface="virtual", channel=ch) for name, ch in zip(("can0", "can1"), chans)}
    yield m, far
    m.close()
    for b in far.values():
        b.shutdown()


def _answer(far, m, j: int, counts: int) -> None:
    """Drive j's answer to a SYNC, packed here from the CiA tables: TPDO1, position ``counts`` and velocity
    -``counts``; with the config's dual-encoder drives also TPDO3 (0x380 + node), 0x60E4:01 = 3·``counts``."""
    d = m.cfg.drives[j]
    bus = far[d.channel]
    bus.send(can.Message(arbitration_id=0x180 + d.node_id, data=struct.pack("<ii", counts, -counts),
                         is_extended_id=False))
    if PER_ANSWER == 2:
        bus.send(can.Message(arbitration_id=0x380 + d.node_id, data=struct.pack("<i", 3 * counts),
                             is_extended_id=False))


def _tick(m, far, answers: dict[int, list[int]]):
    """sync(); then each drive's answers in order (default one, position 1000 + tick); collect()."""
    import time

    m.sync()
    k = m.feedback.tick
    for j in range(m.n):
        for counts in answers.get(j, [1000 + k]):
            _answer(far, m, j, counts)
    return m.collect(time.monotonic_ns() + int(DEADLINE_S * 1e9))


def _q(m, j: int, counts: int) -> float:
    return (counts - m._offset[j]) * m._k_pos[j]


def test_two_answers_in_the_tick_after_a_miss_are_the_late_one_then_the_fresh_one(rig):
    m, far = rig
    fb = _tick(m, far, {})
    assert not fb.missing.any()
    fb = _tick(m, far, {0: []})                     # drive 0 misses this SYNC
    assert fb.missing.tolist() == [True] + [False] * 5
    late, dup = fb.counters.late, fb.counters.duplicate
    fb = _tick(m, far, {0: [111, 222]})             # its late answer (111) after the next SYNC, then the fresh one
    assert not fb.missing.any() and not fb.duplicate.any()
    assert fb.q[0] == pytest.approx(_q(m, 0, 222)) and fb.v[0] == pytest.approx(-222 * m._k_pos[0])
    if PER_ANSWER == 2:
        assert fb.q_motor[0] == pytest.approx(3 * 222 * m._k_motor[0])
    assert (fb.counters.late, fb.counters.duplicate) == (late + PER_ANSWER, dup)
    fb = _tick(m, far, {})                          # and back to one answer a SYNC
    assert not fb.missing.any() and (fb.counters.late, fb.counters.duplicate) == (late + PER_ANSWER, dup)


def test_two_answers_in_a_tick_after_an_answered_one_are_a_duplicate(rig):
    """A twin node (two devices as one joint) still shows, in the first tick and every tick after it."""
    m, far = rig
    _tick(m, far, {})
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    for i in range(3):
        fb = _tick(m, far, {3: [10, 20]})
        assert fb.duplicate.tolist() == [False] * 3 + [True, False, False]
        assert fb.q[3] == pytest.approx(_q(m, 3, 10))   # the first is the tick's (which is which is unknown)
        assert (fb.counters.late, fb.counters.duplicate) == (late, dup + PER_ANSWER * (i + 1))


def test_a_late_answer_drained_before_the_sync_leaves_no_answer_owed(rig):
    """Drive 0 misses; its late answer comes before the next SYNC (drained, marked late); two answers in
    the tick after that are a duplicate, not another late one."""
    m, far = rig
    _tick(m, far, {})
    _tick(m, far, {0: []})
    _answer(far, m, 0, 555)                         # after that tick's collect(), before the next sync()
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    fb = _tick(m, far, {0: [30, 40]})
    assert fb.counters.late == late + PER_ANSWER and fb.counters.duplicate == dup + PER_ANSWER and fb.duplicate[0]
    assert not fb.missing.any() and fb.q[0] == pytest.approx(_q(m, 0, 30))


def test_answers_trailing_a_sync_behind_after_a_miss_are_late_when_they_catch_up(rig):
    """Drive 0 misses, then its answers trail one SYNC behind (one a tick, each taken as the tick's: the
    master cannot tell), until it catches up with two in one tick: the second is kept, the first is late."""
    m, far = rig
    _tick(m, far, {})
    _tick(m, far, {0: []})
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    for counts in (100, 101, 102):                  # answers to the SYNC before each of these ticks
        fb = _tick(m, far, {0: [counts]})
        assert not fb.missing.any() and fb.q[0] == pytest.approx(_q(m, 0, counts))
    fb = _tick(m, far, {0: [103, 900]})             # the last trailing answer, then this SYNC's
    assert not fb.duplicate.any() and fb.q[0] == pytest.approx(_q(m, 0, 900))
    assert (fb.counters.late, fb.counters.duplicate) == (late + PER_ANSWER, dup)
    fb = _tick(m, far, {0: [7, 8]})                 # caught up: two answers now are a duplicate
    assert fb.duplicate[0] and fb.counters.duplicate == dup + PER_ANSWER


def test_one_answer_in_the_tick_after_a_miss_is_that_ticks(rig):
    """One answer after a miss cannot be told from a fresh one (the late one may be lost): kept as fresh,
    as the tick after a lost frame must be; nothing counted."""
    m, far = rig
    _tick(m, far, {})
    _tick(m, far, {0: []})
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    fb = _tick(m, far, {0: [777]})
    assert not fb.missing.any() and fb.q[0] == pytest.approx(_q(m, 0, 777))
    assert (fb.counters.late, fb.counters.duplicate) == (late, dup)
    assert np.all(fb.q[1:] == [_q(m, j, 1000 + fb.tick) for j in range(1, 6)])


def _miss_then_one_answer_a_tick(m, far, ticks: int) -> tuple[int, int]:
    """Drive 0 misses a SYNC (after one answered), then answers once a tick for ``ticks`` ticks, each kept as
    the tick's; returns the counters (late, duplicate) as they were after the miss."""
    _tick(m, far, {})
    _tick(m, far, {0: []})
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    for counts in range(100, 100 + ticks):
        fb = _tick(m, far, {0: [counts]})
        assert not fb.missing.any() and fb.q[0] == pytest.approx(_q(m, 0, counts))
    return late, dup


@pytest.mark.parametrize("after", [1, 2, OWED_TICKS])
def test_a_double_answer_within_the_owed_ticks_after_a_miss_is_the_late_one_then_the_fresh_one(rig, after):
    """Two answers ``after`` ticks after a miss (one a tick before them): while the missed answer is owed (up
    to OWED_TICKS) the first is late and the second kept."""
    m, far = rig
    late, dup = _miss_then_one_answer_a_tick(m, far, after - 1)
    fb = _tick(m, far, {0: [50, 60]})
    assert not fb.missing.any() and not fb.duplicate.any() and fb.q[0] == pytest.approx(_q(m, 0, 60))
    assert (fb.counters.late, fb.counters.duplicate) == (late + PER_ANSWER, dup)


@pytest.mark.parametrize("after", [OWED_TICKS + 1, OWED_TICKS + 3])
def test_an_answer_never_paid_is_owed_no_longer_than_the_owed_ticks(rig, after):
    """The missed answer is lost (one answer a tick from then on): ``after`` ticks after the miss, past
    OWED_TICKS, drive 0 owes nothing and two answers in a tick are a duplicate (a twin node), not the late
    one and the fresh one."""
    m, far = rig
    late, dup = _miss_then_one_answer_a_tick(m, far, after - 1)
    fb = _tick(m, far, {0: [50, 60]})
    assert fb.duplicate.tolist() == [True] + [False] * 5 and fb.q[0] == pytest.approx(_q(m, 0, 50))
    assert (fb.counters.late, fb.counters.duplicate) == (late, dup + PER_ANSWER)


def test_a_second_miss_while_owing_owes_its_answer_for_the_owed_ticks_from_then(rig):
    """The bound runs from the newest miss: drive 0 misses, answers for two ticks, misses again; two answers
    OWED_TICKS after the second miss are still the late one and the fresh one."""
    m, far = rig
    _miss_then_one_answer_a_tick(m, far, 2)
    _tick(m, far, {0: []})                          # the second miss, 3 ticks after the first
    late, dup = m.feedback.counters.late, m.feedback.counters.duplicate
    for counts in range(200, 200 + OWED_TICKS - 1):
        _tick(m, far, {0: [counts]})
    fb = _tick(m, far, {0: [50, 60]})               # OWED_TICKS after the second miss
    assert not fb.duplicate.any() and fb.q[0] == pytest.approx(_q(m, 0, 60))
    assert (fb.counters.late, fb.counters.duplicate) == (late + PER_ANSWER, dup)
