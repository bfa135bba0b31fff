"""The drive contract every protocol keeps, back to back against its simulated drives.

Collected by tests/test_drivers_contract.py once per protocol (``FAR_SIDES``) × transport
(``TRANSPORTS``), as python-can's back2back tests do, and by tests/vcan/test_contract_vcan.py. Only the
protocol-neutral :class:`~stoftsmc_drivers.master_base.Feedback` is read here: ``q``, ``missing``,
``enabled``, ``fault``, ``events`` (kind and the protocol's code), ``counters``. The far
side's tick k is its count of the master's syncs from 0, so ``fb.tick - 1`` is the tick a
feedback answers.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from stoftsmc_base.errors import DriveError
from stoftsmc_drivers.master_base import EventKind
from tests.helpers.drive_rig import FAR_SIDES, TRANSPORTS, Rig

# What a module collecting the suite imports (``from tests.helpers.contract_suite import *``): the
# tests and the fixtures they take but ``transport``, which each collecting module gives for its bus.
__all__ = [
    "far",
    "rig_factory",
    "test_a_start_up_pause_longer_than_the_consumer_time_does_not_fault",
    "test_configure_enable_exchange_disable",
    "test_drive_fault_mid_run_is_an_event_in_its_tick_and_a_fault_flag",
    "test_far_side_crash_mid_run_shows_as_missing",
    "test_master_silence_faults_every_drive",
    "test_silent_drive_makes_enable_fail_naming_a_drive_without_feedback",
    "test_silent_drive_mid_run_shows_as_missing",
]

@pytest.fixture(params=FAR_SIDES, ids=lambda f: f.protocol)
def far(request):
    return request.param


@pytest.fixture(params=TRANSPORTS, ids=str)
def transport(request):
    return request.param


@pytest.fixture
def rig_factory(transport, far, tmp_path):
    made = []

    def make(*options, **bus_kw):
        r = Rig(transport, far, tmp_path, *options, **bus_kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def events_of(fb) -> list[tuple[int, int, int, int]]:
    """(tick answered, joint, kind, code) of this feedback's events, heartbeats left out (copied: slots are reused)."""
    ev = fb.events
    return [(fb.tick - 1, ev[i].joint, ev[i].kind, ev[i].code) for i in range(len(ev))
            if ev[i].kind != EventKind.HEARTBEAT]


def up(rig, cyclic: bool = True):
    """Set up and enable; then, as the daemon does, the cyclic loop: only sync() heartbeats."""
    rig.master.configure()
    rig.master.enable(timeout=2.0 * rig.transport.slow)
    rig.master.set_cyclic(cyclic)
    return rig.master


def test_configure_enable_exchange_disable(rig_factory, far):
    rig = rig_factory()
    m = up(rig)
    fb = m.feedback
    assert fb.enabled.all() and not fb.fault.any() and not fb.missing.any()
    q0 = fb.q.copy()
    tau = np.array([5.0, -5.0, 5.0, 1.0, -1.0, 1.0])
    for _ in range(100):
        fb = rig.tick(tau)
        assert not fb.missing.any() and events_of(fb) == []
    assert np.all(np.sign(fb.q - q0) == np.sign(tau))          # the stand-in plant moved with the torque
    # I = tau / (gear · efficiency · kt), per the drives of tests/helpers/drive_rig.py
    assert np.allclose(m.current, [t / (101 * 0.9 * kt) for t, kt in zip(tau, [0.11] * 3 + [0.05] * 3)], rtol=0.03)
    # a late frame is the host's timing (an answer after its tick's deadline, counted, dropped); a malformed,
    # unknown, duplicate or error frame is a defect
    c = fb.counters
    assert (c.bad_dlc, c.unknown_id, c.duplicate, c.error_frames, c.events_lost) == (0, 0, 0, 0, 0), c
    m.disable(timeout=2.0 * rig.transport.slow)
    assert not m.feedback.enabled.any() and not m.feedback.fault.any()
    code, out, err = rig.close()
    if not rig.transport.in_process:                             # close() ends the far side (simdrive --once)
        assert code == 0 and far.goodbye in err, (out, err)


def test_drive_fault_mid_run_is_an_event_in_its_tick_and_a_fault_flag(rig_factory, far):
    rig = rig_factory(*far.fault(_cfg(far), 1, 20, far.fault_code))
    m = up(rig)
    seen, texts = [], []
    for _ in range(40):
        fb = rig.tick()
        seen += events_of(fb)
        texts += [str(fb.events[i]) for i in range(len(fb.events)) if fb.events[i].kind == EventKind.FAULT]
    assert seen == [(20, 1, EventKind.FAULT, far.fault_code)], "one FAULT event, in the tick the drive sent it"
    assert f"0x{far.fault_code:04X}" in texts[0] and "joint 2" in texts[0], texts   # joint index 1, named 1-based
    assert fb.fault.tolist() == [False, True, False, False, False, False]
    assert fb.enabled.tolist() == [True, False, True, True, True, True]


def test_silent_drive_mid_run_shows_as_missing(rig_factory, far, transport):
    # the silent drive's ticks are long (below) and the master's heartbeat goes out with its SYNCs: the
    # drives' consumer time is scaled like those ticks (in the QEMU guest 4.5 s each), or they would
    # fault on a silent master (EMCY 0x8130), which is another test
    rig = rig_factory(*far.silence(_cfg(far), 4, 30), heartbeat_consumer_ms=int(3000 * transport.slow))
    m = up(rig)
    missing = []
    for _ in range(36):
        # the silent drive's ticks wait out the deadline: 0.3 s (x the transport's slowness), long
        # enough that a loaded host's late answer from the other drives is not missing
        fb = rig.tick(deadline_s=0.3 * rig.transport.slow if m.feedback.tick >= 30 else None)
        missing.append((fb.tick - 1, np.flatnonzero(fb.missing).tolist()))
        assert events_of(fb) == [], [str(fb.events[i]) for i in range(len(fb.events))]
    first = next(k for k, js in missing if js)
    assert first == 30 and all(js == [4] for k, js in missing if k >= 30), missing
    assert all(js == [] for k, js in missing if k < 30)


def test_silent_drive_makes_enable_fail_naming_a_drive_without_feedback(rig_factory, far, transport):
    # The master's heartbeat consumer would name the silent drive too ("heartbeat lost"); its time is
    # set past enable's timeout, so this test sees the feedback check (in the slow guest too).
    rig = rig_factory(*far.silence(_cfg(far), 5, 0), heartbeat_consumer_ms=int(3000 * transport.slow))
    rig.master.configure()
    # enable() names the first drive short of feedback in its last round; on a slow host (the QEMU
    # guest) that can be a live drive whose answer was late, so the silent one is checked apart
    with pytest.raises(DriveError, match=r"^enable: joint \d \(.*\): no feedback"):
        rig.master.enable(timeout=1.0 * rig.transport.slow)
    fb = rig.tick()
    assert np.flatnonzero(fb.missing).tolist() == [5]


def test_far_side_crash_mid_run_shows_as_missing(rig_factory, far):
    rig = rig_factory(*far.crash(40))
    m = up(rig)
    fb = None
    for _ in range(45):
        fb = rig.tick(deadline_s=0.1 * rig.transport.slow if m.feedback.tick >= 40 else None)
        if fb.tick - 1 < 40:
            assert not fb.missing.any()
    assert fb.missing.all()
    code, _, _ = rig.close()
    assert code == far.crash_code


def _silence(rig_factory, transport, cyclic: bool):
    """Enable, stop sending anything for 1.5 s (longer than the drives' consumer time), then 3 ticks:
    (the last feedback, the events of those ticks)."""
    # Producer time scaled too: in the slow guest the un-read heartbeats of a 1.5 s·slow silence would
    # overflow the socket's receive queue (~200 frames) and push out the EMCYs looked for.
    rig = rig_factory(heartbeat_producer_ms=int(50 * transport.slow), heartbeat_consumer_ms=int(400 * transport.slow))
    up(rig, cyclic=cyclic)
    time.sleep(1.5 * rig.transport.slow)
    seen = []
    for _ in range(3):
        fb = rig.tick()
        seen += events_of(fb)
    return fb, seen


def test_master_silence_faults_every_drive(rig_factory, far, transport):
    """The master 'dies' in the cyclic loop (no sync, no heartbeat): every drive's heartbeat consumer faults it."""
    fb, seen = _silence(rig_factory, transport, cyclic=True)
    assert fb.fault.all() and not fb.enabled.any()
    assert sorted((j, kind, code) for _, j, kind, code in seen) == [(j, EventKind.FAULT, far.master_lost_code)
                                                                   for j in range(6)]


def test_a_start_up_pause_longer_than_the_consumer_time_does_not_fault(rig_factory, far, transport):
    """Outside the cyclic loop the master heartbeats on its own: a pause between SYNCs in start-up
    (a first compile, a slow SDO set-up) is not a lost master."""
    fb, seen = _silence(rig_factory, transport, cyclic=False)
    assert fb.enabled.all() and not fb.fault.any()
    assert [e for e in seen if e[2] == EventKind.FAULT] == []


# ---------------------------------------------------------------------- helpers

def _cfg(far):
    """A config with the suite's drive layout, for the option builders (node names only)."""
    from tests.helpers.drive_rig import make_config

    return make_config("virtual", ("a", "b"), protocol=far.protocol)

