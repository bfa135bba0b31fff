"""CiA 402 specifics of the master against the simulated drives, once per transport (back-to-back).

What every protocol must do is in tests/helpers/contract_suite.py; here the 402 parts:
the statusword's event-driven TPDO2, the quick-stop state sequence, fault reset on
enable, bad-frame counting. ``virtual``: simdrive in a thread; other transports:
``stoftsmc simdrive`` as its own process (tests/helpers/drive_rig.py: TRANSPORTS).
Deadlines are generous: the checks are protocol and behaviour, not 1 ms timing.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from stoftsmc_base.errors import FaultLatched
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.master_base import EventKind
from tests.helpers.drive_rig import FAR_SIDES, TRANSPORTS, Rig

CIA402 = next(f for f in FAR_SIDES if f.protocol == "cia402")
DEADLINE_S = Rig.DEADLINE_S


class Cia402Rig(Rig):
    def __init__(self, transport, tmp_path, *options, **bus_kw):
        super().__init__(transport, CIA402, tmp_path, *options, **bus_kw)

    def record_statuswords(self) -> list[tuple[int, int]]:
        """From now on, every statusword TPDO2 the master decodes, as (joint, statusword)."""
        m, seen = self.master, []
        joint = {(d.channel, c.TPDO2_BASE + d.node_id): j for j, d in enumerate(m.cfg.drives)}
        names = {id(b): name for name, b in m.buses.items()}
        inner = m._on_data                 # every data frame comes through here (_on_frame's too)

        def spy(bus, cob, data):
            j = joint.get((names[id(bus)], cob))
            if j is not None and len(data) == 2:
                seen.append((j, c.TPDO2.unpack(bytes(data))[0]))
            inner(bus, cob, data)

        m._on_data = spy
        return seen


@pytest.fixture(params=TRANSPORTS, ids=str)
def transport(request):
    return request.param


@pytest.fixture
def rig_factory(transport, tmp_path):
    made = []

    def make(*options, **bus_kw):
        r = Cia402Rig(transport, tmp_path, *options, **bus_kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def test_injected_emcy_faults_one_drive_and_only_a_reset_when_asked_clears_it(rig_factory):
    rig = rig_factory("--inject-emcy", "can0:2@20=0x4310")
    m = rig.master
    m.configure()
    m.enable()
    seen = []
    for _ in range(60):
        fb = rig.tick()
        seen += [(e.joint, e.kind, e.code, str(e)) for e in (fb.events[i] for i in range(len(fb.events)))
                 if e.kind != EventKind.HEARTBEAT]
    assert [x[:3] for x in seen] == [(1, EventKind.FAULT, 0x4310)]
    assert seen[0][3] == "EMCY from joint 2 (node 2 on can0): 0x4310 excess temperature drive, error register 0x01"
    assert fb.fault.tolist() == [False, True, False, False, False, False]
    assert c.state_of(int(m.statusword[1])) == c.State.FAULT
    with pytest.raises(FaultLatched, match=r"^joint 2 \(node 2 on can0\) stuck in FAULT .*0x4310 .*faults latch"):
        m.enable()                                               # faults latch: no reset unless asked
    assert c.state_of(int(m.statusword[1])) == c.State.FAULT
    m.enable(reset_faults=True)                                  # fault reset edge, then up again
    assert not m.feedback.fault.any() and m.feedback.enabled.all()


def test_bad_frames_are_counted_not_fatal(rig_factory):
    rig = rig_factory("--garbage", "can1:1@12", "--duplicate", "can0:3@14", "--drop", "can0:1@16")
    m = rig.master
    m.configure()
    m.enable()
    start = m.feedback.tick
    missing_at = []
    for _ in range(30):
        fb = rig.tick()
        if fb.missing.any():
            missing_at.append((fb.tick - 1, np.flatnonzero(fb.missing).tolist()))
    cnt = fb.counters
    # one garbage TPDO1 (3 B) and one unknown id
    assert (cnt.bad_dlc, cnt.unknown_id) == (1, 1), cnt
    # can0:3's TPDO1 and TPDO3 sent twice (the statusword is event-driven, so a drive in steady state sends
    # no TPDO2 to duplicate), each copy counted once: a duplicate in its tick, or late after it. The TPDO1
    # copy comes before the channel's TPDO3s, which the tick waits for; the TPDO3 copy is can0's last frame,
    # and the channels are answered in either order (udp_multicast: one datagram per frame, each channel
    # its own socket): can1 answered first, the tick can end on the first copy before the second comes.
    assert (cnt.duplicate, cnt.late) in ((2, 0), (1, 1)), cnt
    assert missing_at == [(16, [0])], (start, missing_at)


def test_zero_and_quick_stop_then_disable(rig_factory):
    rig = rig_factory()
    m = rig.master
    m.configure()
    m.enable()
    for _ in range(5):
        rig.tick(np.full(6, 3.0))
    seen = rig.record_statuswords()
    m.zero_and_quick_stop()
    fb = m.collect(time.monotonic_ns() + int(DEADLINE_S * 1e9))
    assert not m.current.any() and not fb.missing.any()
    m.disable()
    assert all(c.state_of(int(s)) == c.State.SWITCH_ON_DISABLED for s in m.statusword)
    # every drive reported (event-driven TPDO2) Quick Stop Active, then Switch On Disabled
    for j in range(6):
        states = [c.state_of(sw) for k, sw in seen if k == j]
        assert states == [c.State.QUICK_STOP_ACTIVE, c.State.SWITCH_ON_DISABLED], (j, states)
    m.close()
    m.close()                                        # idempotent


def test_statusword_is_sent_on_nmt_start_and_on_change_only(rig_factory):
    rig = rig_factory()
    m = rig.master
    seen = rig.record_statuswords()
    m.configure()
    t_end = time.monotonic() + DEADLINE_S * 4
    while len(seen) < 6 and time.monotonic() < t_end:      # no SYNC yet: the NMT start sends them
        m._poll(time.monotonic_ns() + 10_000_000, until_done=False)
    assert sorted(j for j, _ in seen) == list(range(6))
    assert all(c.state_of(sw) == c.State.SWITCH_ON_DISABLED for _, sw in seen)
    m.enable()
    by_joint = {j: [c.state_of(sw) for k, sw in seen if k == j] for j in range(6)}
    for states in by_joint.values():   # one TPDO2 per transition, in order (inhibit 1 ms may merge none here)
        assert states[-1] == c.State.OPERATION_ENABLED and states[0] == c.State.SWITCH_ON_DISABLED
        assert all(a != b for a, b in zip(states, states[1:]))
    del seen[:]
    for _ in range(50):
        fb = rig.tick()
        assert not fb.missing.any()
    time.sleep(0.05)
    rig.tick()
    assert seen == []                                      # steady state: no statusword traffic
    assert fb.counters.total_bad() == 0
    assert all(c.state_of(int(s)) == c.State.OPERATION_ENABLED for s in m.statusword)


def test_statusword_every_sync_layout(rig_factory):
    rig = rig_factory(cia402={"statusword": "every_sync"})
    m = rig.master
    m.configure()
    m.enable()
    seen = rig.record_statuswords()
    for _ in range(20):
        fb = rig.tick(np.full(6, 1.0))
        assert not fb.missing.any()
    assert len(seen) == 20 * 6                               # one TPDO2 per drive per SYNC
    assert all(c.state_of(sw) == c.State.OPERATION_ENABLED for _, sw in seen)
    assert fb.counters.total_bad() == 0
    m.disable()
    assert all(c.state_of(int(s)) == c.State.SWITCH_ON_DISABLED for s in m.statusword)


def test_enable_recovers_a_lost_statusword_event(rig_factory):
    rig = rig_factory()
    m = rig.master
    seen = rig.record_statuswords()
    m.configure()
    t_end = time.monotonic() + DEADLINE_S * 4
    while len(seen) < 6 and time.monotonic() < t_end:
        m._poll(time.monotonic_ns() + 10_000_000, until_done=False)
    m._sw_seen[2] = False            # as if drive 3's TPDO2 from NMT start had been lost
    m.statusword[2] = 0
    m.enable(timeout=2.0)            # its first step changes the state, so the drive sends a TPDO2
    assert m._sw_seen[2] and all(c.state_of(int(s)) == c.State.OPERATION_ENABLED for s in m.statusword)


def test_a_twin_node_flags_duplicate_feedback_every_tick(rig_factory):
    rig = rig_factory("--twin", "can1:1@12")
    m = rig.master
    m.configure()
    m.enable()
    start = m.feedback.tick
    dup = []
    for _ in range(30):
        fb = rig.tick()
        dup.append(fb.duplicate.tolist())
    first = 12 - start        # the exchange whose SYNC is tick 12
    assert all(d == [False] * 6 for d in dup[:max(first, 0)])
    assert all(d == [False, False, False, True, False, False] for d in dup[first + 1:])


def test_a_late_answer_is_kept_as_the_sample_of_its_sync_and_marked_late(tmp_path):
    """Joint 1 falls silent at SYNC 16; an answer after that tick's deadline (sent here by hand, before the
    next SYNC) is decoded as its position and velocity, counted late and marked late, not fresh."""
    import can

    rig = Cia402Rig(TRANSPORTS[0], tmp_path, "--silence", "can0:1@16")
    m = rig.master
    m.configure()
    m.enable()
    while m.feedback.tick < 16:
        fb = rig.tick()
        assert not fb.late.any()
    fb = rig.tick()                                       # SYNC 16: joint 1 missing
    assert fb.missing[0]
    d = m.cfg.drives[0]
    counts, cps = 123_456, -789                           # position counts, velocity counts/s
    with can.Bus(interface="virtual", channel=rig.cfg.bus.channels[0].channel) as far:
        far.send(can.Message(arbitration_id=c.TPDO1_BASE + d.node_id, data=c.TPDO1.pack(counts, cps),
                             is_extended_id=False))
    late_before, dup_before = fb.counters.late, fb.counters.duplicate
    fb = rig.tick(deadline_s=0.2)                          # joint 1 still silent: missing
    assert fb.late[0] and fb.counters.late >= late_before + 1   # (a loaded host may make others late too)
    assert fb.counters.duplicate == dup_before             # a late answer is not a second one
    k_pos = m._k_pos[0]                                   # rad per count: decoded as a fresh answer is
    assert fb.missing[0] and fb.q[0] == pytest.approx((counts - m._offset[0]) * k_pos)
    assert fb.v[0] == pytest.approx(cps * k_pos)
    fb = rig.tick(deadline_s=0.2)
    assert not fb.late.any() and fb.missing[0]            # marked for the one tick after it came
    rig.close()
