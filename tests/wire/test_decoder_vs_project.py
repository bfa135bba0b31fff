"""The project's CANopen constants, packers and parsers checked against the independent decoder.

The decoder (:mod:`.cia_decoder`) holds the CiA 301/402 tables' literals; here every value the
project sends or reads is put through both and must agree, over every 16-bit statusword and
controlword and a sweep of torques.
"""

from __future__ import annotations

import struct

import pytest

from stoftsmc_drivers.cia402 import emcy, sdo
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402.sdo_setup import setup_writes

from . import cia_decoder as cia

STATE_NAMES = {c.State.NOT_READY_TO_SWITCH_ON: "Not ready to switch on",
               c.State.SWITCH_ON_DISABLED: "Switch on disabled",
               c.State.READY_TO_SWITCH_ON: "Ready to switch on", c.State.SWITCHED_ON: "Switched on",
               c.State.OPERATION_ENABLED: "Operation enabled", c.State.QUICK_STOP_ACTIVE: "Quick stop active",
               c.State.FAULT_REACTION_ACTIVE: "Fault reaction active", c.State.FAULT: "Fault"}


def test_cob_ids_are_the_predefined_connection_set():
    for base, name in ((c.EMCY_BASE, "EMCY"), (c.TPDO1_BASE, "TPDO1"), (c.TPDO2_BASE, "TPDO2"),
                       (c.TPDO3_BASE, "TPDO3"), (c.TPDO4_BASE, "TPDO4"), (c.RPDO1_BASE, "RPDO1"),
                       (c.RPDO2_BASE, "RPDO2"), (c.RPDO3_BASE, "RPDO3"), (c.RPDO4_BASE, "RPDO4"),
                       (c.SDO_TX_BASE, "SDO_TX"), (c.SDO_RX_BASE, "SDO_RX"), (c.HEARTBEAT_BASE, "HEARTBEAT")):
        for node in (1, 5, 127):
            assert cia.service(base + node) == (name, node)
    assert cia.service(c.NMT_ID) == ("NMT", 0) and cia.service(c.SYNC_ID) == ("SYNC", 0)


def test_controlwords_are_table_28s_literals():
    assert (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.DISABLE_VOLTAGE, c.Cw.QUICK_STOP,
            c.Cw.FAULT_RESET) == (0x0006, 0x0007, 0x000F, 0x0000, 0x0002, 0x0080)
    assert [cia.controlword(int(w)) for w in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION,
                                              c.Cw.DISABLE_VOLTAGE, c.Cw.QUICK_STOP)] == \
        ["shutdown", "switch on", "enable operation", "disable voltage", "quick stop"]
    assert cia.controlword(int(c.Cw.FAULT_RESET), previous=0x0000) == "fault reset"


@pytest.mark.parametrize("start, target, steps", [
    (c.State.SWITCH_ON_DISABLED, c.State.OPERATION_ENABLED, ["shutdown"]),
    (c.State.READY_TO_SWITCH_ON, c.State.OPERATION_ENABLED, ["switch on"]),
    (c.State.SWITCHED_ON, c.State.OPERATION_ENABLED, ["enable operation"]),
    (c.State.OPERATION_ENABLED, c.State.SWITCH_ON_DISABLED, ["disable voltage"]),
    (c.State.QUICK_STOP_ACTIVE, c.State.OPERATION_ENABLED, ["disable voltage"]),
])
def test_next_controlword_gives_the_standards_command(start, target, steps):
    assert [cia.controlword(int(c.next_controlword(start, 0, target)))] == steps


def test_fault_reset_is_an_edge():
    # from Fault the master alternates 0x0000 / 0x0080: every 0x0080 it sends follows a 0x0000
    prev, names = 0x0000, []
    for _ in range(4):
        cw = int(c.next_controlword(c.State.FAULT, prev, c.State.OPERATION_ENABLED))
        names.append(cia.controlword(cw, prev))
        prev = cw
    assert names == ["fault reset", "disable voltage", "fault reset", "disable voltage"]


def test_state_of_agrees_with_table_30_for_every_statusword():
    for sw in range(0x10000):
        mine, theirs = cia.statusword(sw), c.state_of(sw)
        assert mine == (None if theirs is None else STATE_NAMES[theirs]), hex(sw)
    for state, bits in c.STATUS_BITS.items():
        assert cia.statusword(bits) == STATE_NAMES[state]


@pytest.mark.parametrize("cw, permille", [(0x000F, 0), (0x000F, 1000), (0x0007, -1000), (0x0002, 32767),
                                          (0x0006, -32768), (0x000F, 123)])
def test_rpdo1_packer_decodes_to_what_was_commanded(cw, permille):
    od = cia.NodeDictionary({(0x1400, 1): (0x201).to_bytes(4, "little"), (0x1600, 0): b"\x02"})
    for i, e in enumerate(c.RPDO1_MAP):
        od.written[(0x1600, i + 1)] = e.to_bytes(4, "little")
    buf = bytearray(4)
    c.RPDO1.pack_into(buf, 0, cw, permille)
    assert od.decode_pdo("RPDO1", bytes(buf)) == {0x6040: cw, 0x6071: permille}


def test_tpdo_layouts_decode_under_their_own_mappings():
    od = cia.NodeDictionary({(0x1800, 1): (0x181).to_bytes(4, "little"), (0x1A00, 0): b"\x02",
                             (0x1801, 1): (0x281).to_bytes(4, "little"), (0x1A01, 0): b"\x01"})
    for i, e in enumerate(c.TPDO1_MAP):
        od.written[(0x1A00, i + 1)] = e.to_bytes(4, "little")
    od.written[(0x1A01, 1)] = c.TPDO2_MAP[0].to_bytes(4, "little")
    assert od.decode_pdo("TPDO1", c.TPDO1.pack(-5, 2**31 - 1)) == {0x6064: -5, 0x606C: 2**31 - 1}
    assert od.decode_pdo("TPDO2", c.TPDO2.pack(0x1237)) == {0x6041: 0x1237}


def test_sdo_frames_and_abort_codes():
    for data in (b"\x0a", b"\x01\x02", b"\x01\x02\x03\x04"):
        s = cia.sdo(0x601, sdo.download_request(0x6060, 0, data))
        assert (s.command, s.index, s.sub, s.value) == ("initiate download", 0x6060, 0, data)
    r = cia.sdo(0x581, sdo.download_response(0x6060, 0))
    assert (r.direction, r.command, r.index) == ("response", "initiate download", 0x6060)
    u = cia.sdo(0x581, sdo.upload_response(0x1000, 0, struct.pack("<I", 0x00020192)))
    assert (u.command, u.value) == ("initiate upload", struct.pack("<I", 0x00020192))
    assert cia.sdo(0x601, sdo.upload_request(0x1000, 0)).command == "initiate upload"
    for code in sdo.ABORT:
        a = cia.sdo(0x581, sdo.abort(0x1234, 5, code))
        assert (a.command, a.index, a.sub, a.abort) == ("abort", 0x1234, 5, code)
        assert code in cia.ABORT_CODES, f"0x{code:08X}: not a CiA 301 abort code"
        assert sdo.parse(sdo.abort(0x1234, 5, code))[0] == 0x80


def test_setup_writes_are_expedited_downloads_of_the_standards_objects():
    from stoftsmc_daemon.config import load_config
    from tests.helpers.configs import REPO

    cfg = load_config(REPO / "config" / "demo.yaml")
    d = cfg.bus.drives[0]
    od = cia.NodeDictionary()
    for w in setup_writes(d, cfg.bus):
        s = cia.sdo(0x600 + d.node_id, sdo.download_request(w.index, w.sub, w.data))
        od.written[(s.index, s.sub)] = s.value
    assert od.pdo("RPDO1") == (0x200 + d.node_id, [0x6040, 0x6071])
    assert od.pdo("TPDO1") == (0x180 + d.node_id, [0x6064, 0x606C])
    assert od.u(0x6060, 0) == 10 and od.u(0x1017, 0) == cfg.bus.heartbeat_producer_ms
    # demo.yaml leaves the motor encoder unmapped: TPDO3 disabled (COB-ID bit 31)
    assert od.u(0x1802, 1) == 0x8000_0000 | (0x380 + d.node_id)


def test_dual_encoder_drives_map_0x60e4_sub_1_into_tpdo3_every_sync():
    from stoftsmc_daemon.config import load_config_data, parse_config
    from tests.helpers.configs import REPO

    raw = load_config_data(REPO / "config" / "demo.yaml")
    raw["bus"]["cia402"]["motor_position_pdo"] = True
    cfg = parse_config(raw)
    for d in cfg.bus.drives:
        od = cia.NodeDictionary()
        for w in setup_writes(d, cfg.bus):
            s = cia.sdo(0x600 + d.node_id, sdo.download_request(w.index, w.sub, w.data))
            od.written[(s.index, s.sub)] = s.value
        assert od.pdo("TPDO3") == (0x380 + d.node_id, [0x60E4]) and od.pdo_subs("TPDO3") == [(0x60E4, 1)]
        assert od.u(0x1802, 2) == 1                          # transmission type 1: every SYNC
        assert od.pdo("TPDO1") == (0x180 + d.node_id, [0x6064, 0x606C])
        assert od.decode_pdo("TPDO3", c.TPDO3.pack(-123456)) == {0x60E4: -123456}
        assert od.u(0x1803, 1) == 0x8000_0000 | (0x480 + d.node_id)        # TPDO4 still off


def test_emcy_and_nmt_frames():
    assert cia.emcy(emcy.encode(0x4310, 0x09)) == (0x4310, 0x09, b"\0\0\0\0\0")
    frame = bytes([0x30, 0x81, 0x11, 1, 2, 3, 4, 5])        # 0x8130 heartbeat/life guard error
    assert emcy.decode(frame)[:2] == cia.emcy(frame)[:2] == (0x8130, 0x11)
    for cmd, name in ((c.NmtCommand.START, "start"), (c.NmtCommand.STOP, "stop"),
                      (c.NmtCommand.PRE_OPERATIONAL, "enter pre-operational"), (c.NmtCommand.RESET_NODE, "reset node"),
                      (c.NmtCommand.RESET_COMMUNICATION, "reset communication")):
        assert cia.nmt(c.NMT.pack(cmd, 3)) == (name, 3)
    for st, name in ((c.NmtState.BOOTUP, "boot-up"), (c.NmtState.STOPPED, "stopped"),
                     (c.NmtState.OPERATIONAL, "operational"), (c.NmtState.PRE_OPERATIONAL, "pre-operational")):
        assert cia.heartbeat(bytes([st])) == name
