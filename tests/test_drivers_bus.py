"""Master against the simulated drives, one suite over three buses (python-can back2back_test habit).

``virtual``: simdrive in a thread of this process. ``localcan`` (the built-in bus) and
``udp_multicast``: ``stoftsmc simdrive`` as its own process. The vcan variant lives in tests/vcan/test_drive_vcan.py.
Deadlines are generous: the checks are protocol and behaviour, not 1 ms timing.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from stoftsmc_drivers import cia402 as c
from stoftsmc_drivers.master import DriveMaster
from stoftsmc_daemon.errors import DriveError

from tests.test_drivers_support import ProcessSim, ThreadSim, injections, make_config, unique_channels, write_config

DEADLINE_S = 0.5


class Rig:
    def __init__(self, bus: str, tmp_path, *options: str, **bus_kw):
        self.bus = bus
        groups = ("v0-" + tmp_path.name, "v1-" + tmp_path.name) if bus == "virtual" else unique_channels(bus)
        bus_kw.setdefault("heartbeat_consumer_ms", 3000)   # shared, noisy host: no spurious heartbeat loss
        self.cfg = make_config(bus, groups, **bus_kw)
        if bus == "virtual":
            self.sim = ThreadSim(self.cfg, injections(self.cfg, *options))
        else:
            self.sim = ProcessSim(write_config(tmp_path / "bus.yaml", bus, groups, **bus_kw), *options)
        self.master = DriveMaster(self.cfg.bus, self.cfg.h)
        self.master.open()

    def record_statuswords(self) -> list[tuple[int, int]]:
        """From now on, every statusword TPDO2 the master decodes, as (joint, statusword)."""
        m, seen = self.master, []
        joint = {(d.channel, c.TPDO2_BASE + d.node_id): j for j, d in enumerate(m.cfg.drives)}
        names = {id(b): name for name, b in m.buses.items()}
        inner = m._on_frame

        def spy(bus, msg):
            j = joint.get((names[id(bus)], msg.arbitration_id))
            if j is not None and len(msg.data) == 2 and not (msg.is_error_frame or msg.is_extended_id):
                seen.append((j, c.TPDO2.unpack(bytes(msg.data))[0]))
            inner(bus, msg)

        m._on_frame = spy
        return seen

    def tick(self, tau=None):
        m = self.master
        m.sync()
        fb = m.collect(time.monotonic_ns() + int(DEADLINE_S * 1e9))
        m.write(np.zeros(6) if tau is None else tau)
        return fb

    def close(self):
        self.master.close()
        if self.bus == "virtual":
            self.sim.stop()
            return None
        return self.sim.stop()


@pytest.fixture(params=["virtual", "localcan", "udp_multicast"])
def bus(request):
    return request.param


@pytest.fixture
def rig_factory(bus, tmp_path):
    made = []

    def make(*options, **bus_kw):
        r = Rig(bus, tmp_path, *options, **bus_kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def test_configure_enable_exchange_disable(rig_factory):
    rig = rig_factory()
    m = rig.master
    m.configure()
    m.enable()
    assert all(c.state_of(int(s)) == c.State.OPERATION_ENABLED for s in m.feedback.statusword)
    q0 = m.feedback.q.copy()
    tau = np.array([5.0, -5.0, 5.0, 1.0, -1.0, 1.0])
    for _ in range(100):
        fb = rig.tick(tau)
        assert not fb.missing.any()
    assert np.all(np.sign(fb.q - q0) == np.sign(tau))          # the stand-in plant moved with the torque
    assert np.allclose(m.current, [t / (101 * 0.9 * kt) for t, kt in zip(tau, [0.11] * 3 + [0.05] * 3)], rtol=0.03)
    assert fb.counters.total_bad() == 0 and fb.counters.emcy == 0
    m.disable()
    assert all(c.state_of(int(s)) == c.State.SWITCH_ON_DISABLED for s in m.feedback.statusword)
    out = rig.close()
    if out is not None:                                          # --once: NMT reset from close() ends it
        code, stdout, stderr = out
        assert code == 0 and "NMT reset" in stdout


def test_injected_emcy_faults_one_drive_and_enable_resets_it(rig_factory):
    rig = rig_factory("--inject-emcy", "can0:2@20=0x4310")
    m = rig.master
    m.configure()
    m.enable()
    seen = []
    for _ in range(60):
        fb = rig.tick()
        seen += fb.emcy
    assert [(e.joint, e.code) for e in seen] == [(1, 0x4310)]
    assert "excess temperature drive" in str(seen[0])
    assert fb.faulted.tolist() == [False, True, False, False, False, False]
    assert c.state_of(int(fb.statusword[1])) == c.State.FAULT
    m.enable()                                                   # fault reset edge, then up again
    assert not m.feedback.faulted.any()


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
    # one garbage TPDO1 (3 B) and one unknown id; the duplicated TPDO1 (the statusword is event-driven,
    # so a drive in steady state sends no TPDO2 to duplicate)
    assert cnt.bad_dlc >= 1 and cnt.unknown_id >= 1 and cnt.duplicate >= 1 and cnt.late == 0
    assert missing_at == [(16, [0])], (start, missing_at)


def test_silent_drive_makes_enable_name_it(rig_factory):
    rig = rig_factory("--silence", "can1:3@0")
    rig.master.configure()
    with pytest.raises(DriveError, match=r"enable: joint 5 \(node 3 on can1\): no feedback"):
        rig.master.enable(timeout=1.0)


def test_master_silence_trips_heartbeat_consumer(rig_factory):
    rig = rig_factory(heartbeat_producer_ms=50, heartbeat_consumer_ms=400)
    m = rig.master
    m.configure()
    m.enable()
    time.sleep(1.5)                        # the master "dies": no SYNC, no heartbeat
    codes = []
    for _ in range(3):
        fb = rig.tick()
        codes += [e.code for e in fb.emcy]
    assert fb.faulted.all()
    assert codes.count(0x8130) == 6


def test_drive_exit_shows_as_missing(rig_factory, bus):
    if bus == "virtual":
        pytest.skip("--exit-at ends the simdrive process; the thread variant has nothing to exit")
    rig = rig_factory("--exit-at", "40")
    m = rig.master
    m.configure()
    m.enable()
    m.sync()
    fb = None
    for _ in range(45):
        m.sync()
        fb = m.collect(time.monotonic_ns() + 100_000_000)
    assert fb.missing.all()
    code, stdout, _ = rig.sim.stop()
    assert code == 3 and "exit at tick 40" in stdout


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
    assert all(c.state_of(int(s)) == c.State.SWITCH_ON_DISABLED for s in m.feedback.statusword)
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
    assert all(c.state_of(int(s)) == c.State.OPERATION_ENABLED for s in fb.statusword)


def test_statusword_every_sync_layout(rig_factory):
    rig = rig_factory(statusword="every_sync")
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
    assert all(c.state_of(int(s)) == c.State.SWITCH_ON_DISABLED for s in m.feedback.statusword)


def test_enable_recovers_a_lost_statusword_event(rig_factory):
    rig = rig_factory()
    m = rig.master
    seen = rig.record_statuswords()
    m.configure()
    t_end = time.monotonic() + DEADLINE_S * 4
    while len(seen) < 6 and time.monotonic() < t_end:
        m._poll(time.monotonic_ns() + 10_000_000, until_done=False)
    m._sw_seen[2] = False            # as if drive 3's TPDO2 from NMT start had been lost
    m.feedback.statusword[2] = 0
    m.enable(timeout=2.0)            # its first step changes the state, so the drive sends a TPDO2
    assert m._sw_seen[2] and all(c.state_of(int(s)) == c.State.OPERATION_ENABLED for s in m.feedback.statusword)
