"""Every decoder and frame handler survives arbitrary frames: counted or rejected, never raised.

Also the simulated drive's refusals (SDO aborts, EMCY on a wrong RPDO length)
with the codes of CiA 301 §7.2.4.3.17 and Table 21.
"""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import cia402 as c
from drivers import emcy, sdo
from drivers.master import DriveMaster
from drivers.simnode import SimNode

from tests.test_drivers_support import make_config

CFG = make_config("virtual", ("fz0", "fz1"))

frames = st.builds(
    lambda i, d, ext, rtr, err: can.Message(arbitration_id=i, data=d, is_extended_id=ext,
                                            is_remote_frame=rtr and not err, is_error_frame=err),
    st.one_of(st.integers(0, 0x7FF), st.sampled_from([0x80, 0x181, 0x281, 0x81, 0x581, 0x701, 0x77F])),
    st.binary(max_size=8), st.booleans(), st.booleans(), st.booleans())


@pytest.fixture(scope="module")
def master():
    m = DriveMaster(CFG.bus, CFG.h)
    m.open()
    yield m
    m.close()


@settings(max_examples=400, deadline=None)
@given(st.lists(frames, max_size=20), st.booleans())
def test_master_on_frame_never_raises(master, msgs, in_tick):
    bus = master.buses["can0"]
    master._in_tick = in_tick
    before = master.feedback.counters.total_bad() + master.feedback.counters.emcy
    for msg in msgs:
        master._on_frame(bus, msg)
    fb = master.collect(0)                    # deadline already past: decode what is there
    assert fb.q.shape == (6,) and fb.missing.dtype == bool
    assert master.feedback.counters.total_bad() + master.feedback.counters.emcy >= before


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


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=8), st.integers(0, 0xFFFF))
def test_pure_decoders_never_raise(data, sw):
    emcy.decode(data)
    p = sdo.parse(data)
    if p is not None:
        sdo.expedited_payload(p[0], p[3])
    c.state_of(sw)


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
    assert _abort_code(_sdo(n, bytes.fromhex("2160600000000000"))) == 0x05040001             # segmented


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
