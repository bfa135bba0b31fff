"""Every decoder and frame handler survives arbitrary frames: counted or rejected, never raised.

Also the simulated drive's refusals (SDO aborts, EMCY on a wrong RPDO length)
with the codes of CiA 301 §7.2.4.3.17 and Table 21.
"""

from __future__ import annotations

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stoftsmc_drivers.cia402 import emcy, sdo
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.master import DriveMaster
from stoftsmc_drivers.sim.node import SimNode
from tests.helpers.drive_rig import make_config

CFG = make_config("virtual", ("fz0", "fz1"))
CFG_EVERY_SYNC = make_config("virtual", ("fz2", "fz3"), cia402={"statusword": "every_sync"})
CFG_ONE_TPDO = make_config("virtual", ("fz4", "fz5"), cia402={"motor_position_pdo": False})

frames = st.builds(
    lambda i, d, ext, rtr, err: can.Message(arbitration_id=i, data=d, is_extended_id=ext,
                                            is_remote_frame=rtr and not err, is_error_frame=err),
    st.one_of(st.integers(0, 0x7FF), st.sampled_from([0x80, 0x181, 0x281, 0x283, 0x381, 0x81, 0x581, 0x701, 0x77F])),
    st.binary(max_size=8), st.booleans(), st.booleans(), st.booleans())


@pytest.fixture(scope="module", params=["on_change", "every_sync"])
def master(request):
    cfg = CFG if request.param == "on_change" else CFG_EVERY_SYNC
    m = DriveMaster(cfg.bus, cfg.h)
    m.open()
    yield m
    m.close()


@settings(max_examples=400, deadline=None)
@given(st.lists(frames, max_size=20), st.booleans())
def test_master_on_frame_never_raises(master, msgs, in_tick):
    bus = master.buses["can0"]
    master._in_tick = in_tick
    before = master.feedback.counters.total_bad() + master.feedback.counters.events
    for msg in msgs:
        master._on_frame(bus, msg)
    fb = master.collect(0)                    # deadline already past: decode what is there
    assert fb.q.shape == (6,) and fb.missing.dtype == bool and master.statusword.dtype == np.uint16
    assert fb.enabled.dtype == bool and fb.fault.dtype == bool and len(fb.events) <= len(fb.events.slots)
    assert master.feedback.counters.total_bad() + master.feedback.counters.events >= before


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0x181, 0x182, 0x281, 0x282, 0x381, 0x382]),
                          st.binary(min_size=0, max_size=8)), max_size=12))
def test_master_tick_completeness_follows_the_layout(master, pdos):
    """on_change: a tick is complete on TPDO1 and the motor encoder's TPDO3 (feedback dual) and TPDO2 is
    never late/duplicate; every_sync: TPDO2 needed too. Each example starts with no answer owed: a
    drive that missed the last example's SYNC gets its late answer before this SYNC, so here the first
    answer counts and every further one is a duplicate (answers owed: tests/test_late_answers.py)."""
    bus = master.buses["can0"]
    every = master.cfg.options.statusword == "every_sync"
    master._in_tick = False                   # after collect(), before the next sync()
    for cob, size in ((0x181, 8), (0x182, 8), (0x381, 4), (0x382, 4)):
        master._on_frame(bus, can.Message(arbitration_id=cob, data=bytes(size), is_extended_id=False))
    master.sync()
    c0 = dict(vars(master.feedback.counters))
    good1, good2, good3, motor = set(), set(), set(), {}
    for cob, data in pdos:
        master._on_frame(bus, can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        if cob < 0x280 and len(data) == 8:
            good1.add(cob - 0x180)
        elif 0x280 < cob < 0x380 and len(data) == 2:
            good2.add(cob - 0x280)
        elif cob > 0x380 and len(data) == 4:
            good3.add(cob - 0x380)
            motor.setdefault(cob - 0x380, int.from_bytes(data, "little", signed=True))   # the first one counts
    fb = master.collect(0)
    for node in (1, 2):
        j = node - 1
        assert fb.missing[j] == (node not in good1 or (every and node not in good2) or node not in good3)
        if node in motor:      # 0x60E4:01 counts of 827392 per joint turn (drive_rig's default)
            assert fb.q_motor[j] == motor[node] * (2 * np.pi / 827392)
    assert fb.missing[2:].all()
    if not every:
        assert fb.counters.late == c0["late"]
        dup = (sum(1 for cob, d in pdos if cob < 0x280 and len(d) == 8) - len(good1)
               + sum(1 for cob, d in pdos if cob > 0x380 and len(d) == 4) - len(good3))
        assert fb.counters.duplicate - c0["duplicate"] == dup
    last = {}
    for cob, data in pdos:
        if 0x280 < cob < 0x380 and len(data) == 2:
            last.setdefault(cob - 0x280, int.from_bytes(data, "little"))
            if not every:
                last[cob - 0x280] = int.from_bytes(data, "little")   # event-driven: the latest wins
    for node, sw in last.items():
        assert master.statusword[node - 1] == sw
        # the neutral fields follow the statusword (CiA 402 Table 30)
        state = c.state_of(sw)
        assert fb.enabled[node - 1] == (state == c.State.OPERATION_ENABLED)
        assert fb.fault[node - 1] == (state in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=8), st.integers(0, 0x7FF), st.integers(0, 255))
def test_simnode_handlers_never_raise(data, cob, cmd):
    n = SimNode(CFG.bus.drives[0])
    n.on_nmt(c.NmtCommand.START if cmd & 1 else c.NmtCommand.PRE_OPERATIONAL)
    n.on_sdo(data)
    n.on_rpdo(cob, data)
    n.on_nmt(cmd)
    n.apply_sync(0.0)
    n.tpdo_frames(0.1, 0.2)
    n.event_frames(0.5)
    n.event_frames(0.5, force=True)


_PDO_OBJECTS = st.sampled_from([(i, s) for i in (0x1400, 0x1401, 0x1600, 0x1800, 0x1801, 0x1803, 0x1A00, 0x1A01)
                                for s in range(5)])
_VALUES = st.one_of(st.integers(0, 0xFFFF_FFFF), st.sampled_from(
    [0, 1, 2, 10, 240, 241, 253, 254, 255, 0x8000_0181, 0x181, 0x8000_0281, 0x281,
     0x60410010, 0x60640020, 0x606C0020, 0x60710010, 0x60400010, 0x60410020]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_PDO_OBJECTS, _VALUES, st.sampled_from(["B", "H", "I"])), max_size=25),
       st.lists(st.floats(0, 1, allow_nan=False), max_size=6))
def test_simnode_pdo_configuration_never_raises(writes, times):
    """Any sequence of mapping / transmission-type / inhibit writes: answered or aborted, PDOs still pack."""
    import struct

    n = SimNode(CFG.bus.drives[0])
    for (index, sub), value, fmt in writes:
        value &= {"B": 0xFF, "H": 0xFFFF, "I": 0xFFFF_FFFF}[fmt]
        (cob, resp), = n.on_sdo(sdo.download_request(index, sub, struct.pack("<" + fmt, value)))
        assert resp[0] in (sdo.SCS_DOWNLOAD_OK, sdo.CS_ABORT)
    for _cob, stc, _keys, inhibit in n.event_tpdos:
        assert stc.size <= 8 and inhibit >= 0
    for _cob, stc, _keys in n.tpdos:
        assert stc.size <= 8
    out = n.on_nmt(c.NmtCommand.START, 0.0)
    assert all(len(d) <= 8 for _, d in out)
    for t in sorted(times):
        n.apply_sync(t)
        assert all(len(d) <= 8 for _, d in n.tpdo_frames(0.1, 0.2) + n.event_frames(t))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=8), st.integers(0, 0xFFFF))
def test_pure_decoders_never_raise(data, sw):
    emcy.decode(data)
    p = sdo.parse(data)
    if p is not None:
        sdo.expedited_payload(p[0], p[3])
    c.state_of(sw)


def _configured(cfg=CFG, joint: int = 0) -> SimNode:
    """A simulated drive after exactly the master's set-up SDOs (all must be accepted), in Operational."""
    from stoftsmc_drivers.cia402.sdo_setup import setup_writes

    n = SimNode(cfg.bus.drives[joint])
    for w in setup_writes(cfg.bus.drives[joint], cfg.bus):
        assert _sdo(n, sdo.download_request(w.index, w.sub, w.data))[0] == sdo.SCS_DOWNLOAD_OK, str(w)
    return n


def test_simnode_accepts_the_setup_and_compiles_the_layout():
    n = _configured()
    # feedback dual: the motor encoder 0x60E4:01 in TPDO3
    assert [(cob, keys) for cob, _, keys in n.tpdos] == [(0x181, [(0x6064, 0), (0x606C, 0)]), (0x381, [(0x60E4, 1)])]
    assert [(cob, keys, inhibit) for cob, _, keys, inhibit in n.event_tpdos] == [(0x281, [(0x6041, 0)], 0.001)]
    assert list(n.rpdos) == [0x201]
    e = _configured(CFG_EVERY_SYNC)
    assert [cob for cob, _, _ in e.tpdos] == [0x181, 0x281, 0x381] and e.event_tpdos == []
    one = _configured(CFG_ONE_TPDO)
    assert [cob for cob, _, _ in one.tpdos] == [0x181]
    # TPDO3 on the wire: the motor angle in whole counts of its own resolution, the link's in 2^19
    n.on_nmt(c.NmtCommand.START)
    frames = dict(n.tpdo_frames(0.1, 0.0, 0.1 + 1e-3))
    assert c.TPDO1.unpack(frames[0x181]) == (round(0.1 / (2 * np.pi / 2**19)), 0)
    assert frames[0x381] == round((0.1 + 1e-3) / (2 * np.pi / 827392)).to_bytes(4, "little", signed=True)


def test_simnode_statusword_event_on_nmt_start_change_and_inhibit():
    n = _configured()
    sod = c.STATUS_BITS[c.State.SWITCH_ON_DISABLED] | c.SW_REMOTE
    assert n.on_nmt(c.NmtCommand.START, 10.0) == [(0x281, c.TPDO2.pack(sod))]     # once on entering Operational
    assert n.on_nmt(c.NmtCommand.START, 10.1) == []                                # already Operational
    # steady state: TPDO1 every SYNC, no TPDO2
    n.apply_sync(10.2)
    assert [cob for cob, _ in n.tpdo_frames(0.0, 0.0)] == [0x181, 0x381] and n.event_frames(10.2) == []
    # a change at a SYNC: sent at that SYNC
    n.on_rpdo(0x201, c.RPDO1.pack(c.Cw.SHUTDOWN, 0))
    n.apply_sync(10.3)
    n.tpdo_frames(0.0, 0.0)
    rtso = c.STATUS_BITS[c.State.READY_TO_SWITCH_ON] | c.SW_REMOTE
    assert n.event_frames(10.3) == [(0x281, c.TPDO2.pack(rtso))]
    # a change 0.4 ms later: held back by the 1 ms inhibit time, then sent with the current value
    n.on_rpdo(0x201, c.RPDO1.pack(c.Cw.SWITCH_ON, 0))
    n.apply_sync(10.3004)
    n.tpdo_frames(0.0, 0.0)
    assert n.event_frames(10.3004) == [] and n.next_event_s == pytest.approx(10.301)
    assert n.event_frames(10.3009) == []
    son = c.STATUS_BITS[c.State.SWITCHED_ON] | c.SW_REMOTE
    assert n.event_frames(10.301) == [(0x281, c.TPDO2.pack(son))] and n.next_event_s is None
    assert n.event_frames(10.5) == []
    # a fault between SYNCs (heartbeat loss, EMCY) is an event too, no SYNC needed
    n.fault(0x2310)
    (cob, data), = n.event_frames(10.6)
    assert cob == 0x281 and c.state_of(c.TPDO2.unpack(data)[0]) == c.State.FAULT_REACTION_ACTIVE
    # nothing outside Operational
    n.on_nmt(c.NmtCommand.PRE_OPERATIONAL)
    n.apply_sync(10.7)
    assert n.event_frames(10.8) == [] and n.tpdo_frames(0.0, 0.0) == []


def test_simnode_refuses_bad_transmission_types_and_inhibit_while_valid():
    n = SimNode(CFG.bus.drives[0])
    # TPDO2 is valid (factory default): inhibit time may not change (CiA 301 §7.5.2.35)
    assert _abort_code(_sdo(n, sdo.download_request(0x1801, 3, (10).to_bytes(2, "little")))) == 0x06090030
    for bad in (241, 250, 252, 253):                    # reserved / RTR-only: not supported
        assert _abort_code(_sdo(n, sdo.download_request(0x1801, 2, bytes([bad])))) == 0x06090030
    assert _abort_code(_sdo(n, sdo.download_request(0x1401, 3, b"\x00\x00"))) == 0x06090011   # RPDO: no inhibit
    assert _abort_code(_sdo(n, sdo.download_request(0x1801, 3, b"\x0a"))) == 0x06070010       # u16, not u8
    for good in (1, 240, 254, 255):
        assert _sdo(n, sdo.download_request(0x1801, 2, bytes([good])))[0] == sdo.SCS_DOWNLOAD_OK
    assert _sdo(n, sdo.download_request(0x1801, 1, (0x8000_0282).to_bytes(4, "little")))[0] == sdo.SCS_DOWNLOAD_OK
    assert _sdo(n, sdo.download_request(0x1801, 3, (10).to_bytes(2, "little")))[0] == sdo.SCS_DOWNLOAD_OK
    assert _sdo(n, sdo.upload_request(0x1801, 3))[4:6] == b"\x0a\x00"
    # statusword + position + velocity do not fit one TPDO: mapping count refused
    for sub, e in ((1, 0x60410010), (2, 0x60640020), (3, 0x606C0020)):
        _sdo(n, sdo.download_request(0x1A01, 0, b"\x00"))
        assert _sdo(n, sdo.download_request(0x1A01, sub, e.to_bytes(4, "little")))[0] == sdo.SCS_DOWNLOAD_OK
    assert _abort_code(_sdo(n, sdo.download_request(0x1A01, 0, b"\x03"))) == 0x06040042
    # in Operational no PDO parameter may change
    n.on_nmt(c.NmtCommand.START)
    assert _abort_code(_sdo(n, sdo.download_request(0x1801, 2, b"\x01"))) == 0x08000022


def _sdo(n: SimNode, req: bytes) -> bytes:
    (cob, resp), = n.on_sdo(req)
    assert cob == 0x580 + n.node_id
    return resp


def _abort_code(resp: bytes) -> int:
    assert resp[0] == sdo.CS_ABORT
    return int.from_bytes(resp[4:8], "little")


def test_simnode_sdo_aborts_like_a_drive():
    n = SimNode(CFG.bus.drives[0])
    assert _abort_code(_sdo(n, sdo.download_request(0x2000, 0, b"\x01"))) == 0x06020000     # no such object
    assert _abort_code(_sdo(n, sdo.download_request(0x6060, 5, b"\x01"))) == 0x06090011     # no such sub-index
    assert _abort_code(_sdo(n, sdo.download_request(0x6060, 0, b"\x03"))) == 0x06090030     # mode 3 unsupported
    assert _abort_code(_sdo(n, sdo.download_request(0x6041, 0, b"\x00\x00"))) == 0x06010002  # read-only
    assert _abort_code(_sdo(n, sdo.download_request(0x6060, 0, b"\x0a\x00"))) == 0x06070010  # wrong length
    # mapping while the PDO is still valid: refused (CiA 301 §7.4.8.2)
    assert _abort_code(_sdo(n, sdo.download_request(0x1A00, 0, b"\x00"))) == 0x08000022
    assert _sdo(n, sdo.download_request(0x6060, 0, b"\x0a"))[0] == sdo.SCS_DOWNLOAD_OK
    assert _sdo(n, sdo.upload_request(0x6060, 0))[:5] == bytes.fromhex("4f6060000a")
    assert _abort_code(_sdo(n, bytes.fromhex("e160600000000000"))) == 0x05040001             # no such command
    # segmented transfers: tests/test_drive_eds.py


def test_simnode_rpdo_rules():
    n = SimNode(CFG.bus.drives[0])
    assert n.on_rpdo(0x201, b"\x0f\x00") == []                          # pre-operational: ignored
    assert n.rejected["rpdo not operational"] == 1
    n.on_nmt(c.NmtCommand.START)
    n.rpdos[0x201] = (c.RPDO1, [(0x6040, 0), (0x6071, 0)])
    (cob, data), = n.on_rpdo(0x201, b"\x0f\x00\x01")                     # wrong length: EMCY 0x8210
    assert cob == 0x81 and emcy.decode(data)[0] == 0x8210
    n.on_rpdo(0x201, c.RPDO1.pack(0x0F, 500))                           # torque while not enabled
    n.apply_sync(0.0)
    assert n.joint_torque() == 0.0
