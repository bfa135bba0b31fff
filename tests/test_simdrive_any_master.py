"""The simulated drive answers a CANopen master that is not ours: one object dictionary, SDO and PDO alike.

The master here is tests/helpers/raw_master.py (python-can frames and CiA 301/402 literals) or
canopen's own BaseNode402; the statusword is decoded with tests/wire/cia_decoder.py (Table 30),
never with the project's drivers. The drive runs in a thread (tests/helpers/drive_rig.py) on the
built-in ``localcan`` bus. Frames on one channel are handled in arrival order, so an SDO sent
after n SYNCs is answered after those n SYNCs: no wall-clock waits, only bounded ones.
"""

from __future__ import annotations

import math
import struct

import can
import pytest

from tests.helpers.drive_rig import REPO, ThreadSim, make_config, unique_channels
from tests.helpers.raw_master import RawMaster, SdoAbort
from tests.wire.cia_decoder import statusword

NODE = 1                      # joint 0, on can0
CST = 10                      # 0x6060: cyclic synchronous torque, the mode the drive has
SHUTDOWN, SWITCH_ON, ENABLE, DISABLE_VOLTAGE, QUICK_STOP = 0x06, 0x07, 0x0F, 0x00, 0x02
ENGAGE_SYNCS = 30             # bus.brake.engage_s 0.03 s at h = 1 ms
RELEASE_SYNCS = 60            # bus.brake.release_s 0.06 s
# SDO object sizes (bytes) and signedness
U16, I8, I16, I32 = (2, False), (1, True), (2, True), (4, True)


@pytest.fixture
def rig():
    chans = unique_channels("localcan")
    cfg = make_config("localcan", chans)
    assert cfg.h == 0.001 and list(cfg.bus.brake.engage_s) == [0.03] * 6
    assert list(cfg.bus.brake.release_s) == [0.06] * 6
    sim = ThreadSim(cfg)
    bus = can.Bus(interface="localcan", channel=chans[0])
    yield RawMaster(bus), chans[0]
    bus.shutdown()
    sim.stop()


def read(m: RawMaster, index: int, kind=U16, node: int = NODE) -> int:
    return m.upload(node, index, 0, signed=kind[1])


def write(m: RawMaster, index: int, value: int, kind=U16, node: int = NODE) -> None:
    m.download(node, index, 0, value, kind[0])


def state(m: RawMaster, node: int = NODE) -> str | None:
    return statusword(read(m, 0x6041, node=node))


def test_statusword_after_boot_and_in_every_nmt_state(rig):
    m, _ = rig
    for node in (1, 2, 3):                                  # pre-operational after boot
        sw = read(m, 0x6041, node=node)
        assert sw & 0x004F == 0x0040 and sw & 0x0200, f"node {node}: 0x{sw:04X}"
        assert statusword(sw) == "Switch on disabled"
    write(m, 0x6040, SHUTDOWN)
    assert state(m) == "Ready to switch on"
    m.nmt(0x02, NODE)                                       # stopped: no SDO at all
    m.seen.clear()
    m.send(0x600 + NODE, bytes([0x40, 0x41, 0x60, 0, 0, 0, 0, 0]))
    m.drain()
    assert not [f for f in m.seen if f.arbitration_id == 0x580 + NODE]
    m.nmt(0x80, NODE)                                       # back to pre-operational: the state kept
    assert state(m) == "Ready to switch on"
    m.nmt(0x01, NODE)                                       # operational: TPDO1 (0x6041, event) on start
    tpdo = m.wait_for(0x180 + NODE)
    assert struct.unpack("<H", tpdo.data)[0] == read(m, 0x6041)
    assert state(m) == "Ready to switch on"
    m.nmt(0x81, NODE)                                       # reset node: boot-up, then Switch on disabled
    assert bytes(m.wait_for(0x700 + NODE).data) == b"\x00"
    assert state(m) == "Switch on disabled"


def test_sdo_controlword_walks_the_power_state_machine_without_sync(rig):
    m, _ = rig
    write(m, 0x6040, SHUTDOWN)
    assert state(m) == "Ready to switch on"
    write(m, 0x6040, SWITCH_ON)
    assert state(m) == "Switched on"
    write(m, 0x6040, ENABLE)
    assert state(m) == "Switched on"                        # no mode of operation yet: stays
    write(m, 0x6060, CST, I8)
    assert read(m, 0x6061, I8) == CST                       # display follows at once, no SYNC
    write(m, 0x6040, ENABLE)
    sw = read(m, 0x6041)
    assert statusword(sw) == "Operation enabled" and sw & 0x006F == 0x0027
    assert read(m, 0x6040) == ENABLE
    with pytest.raises(SdoAbort) as e:                      # CSP: a mode this drive does not have
        write(m, 0x6060, 8, I8)
    assert e.value.code == 0x06090030
    assert read(m, 0x6061, I8) == CST
    write(m, 0x6040, DISABLE_VOLTAGE)                       # the brake never opened (no time passed)
    assert state(m) == "Switch on disabled"
    write(m, 0x6060, 0, I8)
    assert read(m, 0x6061, I8) == 0


def test_sdo_disable_waits_for_the_brake_counted_in_syncs(rig):
    m, _ = rig
    write(m, 0x6060, CST, I8)
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE):
        write(m, 0x6040, cw)
    for _ in range(RELEASE_SYNCS + 5):                      # the brake opens
        m.sync()
    write(m, 0x6040, DISABLE_VOLTAGE)
    assert state(m) == "Operation enabled"                  # torque on until the brake holds
    for _ in range(ENGAGE_SYNCS - 1):
        m.sync()
    assert state(m) == "Operation enabled"
    m.sync()
    assert state(m) == "Switch on disabled"


def _map(m: RawMaster, comm: int, mapping: int, cob: int, entries: list[int], ttype: int) -> None:
    """CiA 301 re-mapping: PDO invalid, count 0, entries, count, transmission type, PDO valid."""
    m.download(NODE, comm, 1, 0x80000000 | cob, 4)
    m.download(NODE, mapping, 0, 0, 1)
    for i, e in enumerate(entries, 1):
        m.download(NODE, mapping, i, e, 4)
    m.download(NODE, mapping, 0, len(entries), 1)
    m.download(NODE, comm, 2, ttype, 1)
    m.download(NODE, comm, 1, cob, 4)


def test_pdo_and_sdo_read_and_write_the_same_objects(rig):
    m, _ = rig
    with pytest.raises(SdoAbort) as e:                      # an RPDO may not write the statusword
        _map(m, 0x1400, 0x1600, 0x200 + NODE, [0x60410010], 1)
    assert e.value.code == 0x06040041
    _map(m, 0x1400, 0x1600, 0x200 + NODE, [0x60400010, 0x60710010], 1)      # RPDO1: cw, target torque
    _map(m, 0x1800, 0x1A00, 0x180 + NODE, [0x60640020, 0x606C0020], 1)      # TPDO1: position, velocity
    _map(m, 0x1801, 0x1A01, 0x280 + NODE, [0x60410010, 0x60610008], 255)    # TPDO2: sw, mode display
    _map(m, 0x1802, 0x1A02, 0x380 + NODE, [0x60400010, 0x60710010, 0x60770010], 1)  # TPDO3: cw, target, actual
    write(m, 0x6060, CST, I8)
    m.nmt(0x01, NODE)
    sw, mode = struct.unpack("<Hb", m.wait_for(0x280 + NODE).data)
    assert (sw, mode) == (read(m, 0x6041), read(m, 0x6061, I8)) and statusword(sw) == "Switch on disabled"
    for cw, name in ((SHUTDOWN, "Ready to switch on"), (SWITCH_ON, "Switched on"), (ENABLE, "Operation enabled")):
        m.send(0x200 + NODE, struct.pack("<Hh", cw, 0))
        m.sync()
        assert statusword(struct.unpack("<Hb", m.wait_for(0x280 + NODE).data)[0]) == name
        assert read(m, 0x6040) == cw and state(m) == name
    m.send(0x200 + NODE, struct.pack("<Hh", ENABLE, 100))
    m.sync()
    pos, vel = struct.unpack("<ii", m.wait_for(0x180 + NODE).data)
    assert struct.unpack("<Hhh", m.wait_for(0x380 + NODE).data) == (ENABLE, 100, 100)
    assert read(m, 0x6071, I16) == 100
    # 100 ‰ of 0.5 N·m rated is 0.4545 A at 0.11 N·m/A (under the 20 A limit): 100 ‰ actual
    assert read(m, 0x6077, I16) == 100
    assert (read(m, 0x6064, I32), read(m, 0x606C, I32)) == (pos, vel)
    write(m, 0x6071, -50, I16)                              # a setpoint by SDO: applied at the next SYNC
    assert read(m, 0x6077, I16) == 100
    m.sync()
    pos, vel = struct.unpack("<ii", m.wait_for(0x180 + NODE).data)
    assert struct.unpack("<Hhh", m.wait_for(0x380 + NODE).data) == (ENABLE, -50, -50)
    assert read(m, 0x6077, I16) == -50
    assert (read(m, 0x6064, I32), read(m, 0x606C, I32)) == (pos, vel)
    write(m, 0x6040, QUICK_STOP)                            # a controlword by SDO, in operational
    assert statusword(struct.unpack("<Hb", m.wait_for(0x280 + NODE).data)[0]) == "Quick stop active"
    assert state(m) == "Quick stop active"
    write(m, 0x6040, QUICK_STOP)                            # the stop ramp ends at a SYNC, not an SDO
    assert state(m) == "Quick stop active"
    m.sync()
    assert statusword(struct.unpack("<Hb", m.wait_for(0x280 + NODE).data)[0]) == "Switch on disabled"
    assert read(m, 0x6077, I16) == 0


def test_canopen_base_node_402_enables_over_sdo(rig):
    import canopen  # a core dependency: no skip
    from canopen.profiles.p402 import BaseNode402

    m, channel = rig
    m.bus.shutdown()                                        # canopen brings its own bus and notifier
    net = canopen.Network()
    net.connect(interface="localcan", channel=channel)
    try:
        node = BaseNode402(NODE, str(REPO / "stoftsmc_drivers" / "eds" / "stoftsmc-simdrive.eds"))
        net.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 30.0                    # a loaded host
        node.TIMEOUT_SWITCH_STATE_FINAL = node.TIMEOUT_SWITCH_STATE_SINGLE = 30.0
        assert node.state == "SWITCH ON DISABLED"
        node.sdo[0x6060].raw = CST
        assert node.sdo[0x6061].raw == CST
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        assert node.sdo[0x6041].raw & 0x006F == 0x0027
        node.state = "SWITCH ON DISABLED"
        assert node.sdo[0x6041].raw & 0x004F == 0x0040
    finally:
        net.disconnect()


def test_position_actual_reads_the_arm_before_any_sync_and_through_a_reset(rig):
    m, _ = rig
    # node 2 is joint 1, at -1.2 rad (config/ur5.yaml robot.initial_position); 2^19 counts per turn,
    # direction +1, offset 0: round(-1.2 · 524288 / 2π) = round(-100131.63)
    expected = round(-1.2 * 524288 / (2 * math.pi))
    assert expected == -100132
    assert read(m, 0x6064, I32, node=2) == expected
    assert read(m, 0x606C, I32, node=2) == 0                # at rest, brakes closed
    m.nmt(0x81, 2)                                          # reset node: the encoder still reads the arm
    m.wait_for(0x700 + 2)
    assert read(m, 0x6064, I32, node=2) == expected


def test_fault_ends_at_a_sync_and_an_sdo_fault_reset_sends_its_emcy_at_once(rig):
    m, _ = rig
    m.download(NODE, 0x1016, 1, (0x7F << 16) | 50, 4)      # consume node 0x7F's heartbeat, 50 ms
    write(m, 0x6060, CST, I8)
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE):
        write(m, 0x6040, cw)
    m.send(0x700 + 0x7F, b"\x05")                           # one heartbeat, then none: lost after 50 ms
    emcy = bytes(m.wait_for(0x080 + NODE).data)
    assert int.from_bytes(emcy[0:2], "little") == 0x8130 and emcy[2] & 0x10   # heartbeat, communication
    assert state(m) == "Fault reaction active"              # 0x6007 = 1: fault; the reaction ends at a SYNC
    write(m, 0x6040, ENABLE)
    assert state(m) == "Fault reaction active"
    m.sync()
    assert state(m) == "Fault"
    m.seen.clear()
    write(m, 0x6040, 0x80)                                  # fault reset (bit 7's edge) by SDO
    emcy = bytes(m.wait_for(0x080 + NODE).data)
    assert emcy[0:3] == b"\x00\x00\x00"                     # error cleared, register 0
    assert state(m) == "Switch on disabled"


def test_event_driven_rpdo_of_the_default_mapping_moves_the_state_machine_without_sync(rig):
    m, _ = rig
    # the EDS defaults: RPDO1 0x200+n maps 0x6040 (type 255), TPDO1 0x180+n maps 0x6041 (type 255)
    write(m, 0x6060, CST, I8)
    m.nmt(0x01, NODE)
    assert statusword(struct.unpack("<H", m.wait_for(0x180 + NODE).data)[0]) == "Switch on disabled"
    for cw, name in ((SHUTDOWN, "Ready to switch on"), (SWITCH_ON, "Switched on"), (ENABLE, "Operation enabled")):
        m.send(0x200 + NODE, struct.pack("<H", cw))
        assert statusword(struct.unpack("<H", m.wait_for(0x180 + NODE).data)[0]) == name
        assert read(m, 0x6040) == cw and state(m) == name
    m.send(0x200 + NODE, b"\x06")                           # one byte short: EMCY 0x8210, nothing applied
    emcy = bytes(m.wait_for(0x080 + NODE).data)
    assert int.from_bytes(emcy[0:2], "little") == 0x8210
    assert state(m) == "Operation enabled"


# 0x6007 abort connection option code (CiA 402 §6.5.2): the reaction to NMT Stopped entered or reset
# communication while Operation Enabled; the state as read back in pre-operational, then after one SYNC
ABORT_REACTIONS = {
    0: ("Operation enabled", "Operation enabled"),              # no action
    1: ("Fault reaction active", "Fault"),                      # fault signal
    2: ("Operation enabled", "Operation enabled"),              # disable voltage: torque on until the brake holds
    3: ("Quick stop active", "Switch on disabled"),             # quick stop (0x605A = 2: ramp, then disable)
}


@pytest.mark.parametrize("nmt", [0x02, 0x82], ids=["stop", "reset-communication"])
@pytest.mark.parametrize("option", sorted(ABORT_REACTIONS))
def test_losing_the_connection_while_enabled_takes_the_0x6007_reaction(rig, option, nmt):
    m, _ = rig
    write(m, 0x6007, option, I16)
    write(m, 0x6060, CST, I8)
    for cw in (SHUTDOWN, SWITCH_ON, ENABLE):
        write(m, 0x6040, cw)
    for _ in range(RELEASE_SYNCS + 5):                      # the brake opens
        m.sync()
    assert state(m) == "Operation enabled"
    m.drain()
    m.seen.clear()
    m.nmt(nmt, NODE)
    if nmt == 0x82:
        assert bytes(m.wait_for(0x700 + NODE).data) == b"\x00"   # boot-up
    m.drain()
    emcys = [bytes(f.data) for f in m.seen if f.arbitration_id == 0x080 + NODE]
    if option == 1 and nmt == 0x82:                         # communication generic, register bit 4
        assert [(int.from_bytes(e[0:2], "little"), e[2]) for e in emcys] == [(0x8100, 0x10)]
    else:                                                   # no EMCY in Stopped (CiA 301), none without a fault
        assert emcys == []
    m.nmt(0x80, NODE)                                       # pre-operational: SDO again
    now, after_sync = ABORT_REACTIONS[option]
    assert state(m) == now
    assert read(m, 0x6007, I16) == option                   # an application object: kept through reset communication
    m.sync()
    assert state(m) == after_sync
    if option == 2:                                         # the disable completes once the brake holds
        assert read(m, 0x6040) == DISABLE_VOLTAGE
        for _ in range(ENGAGE_SYNCS):
            m.sync()
        assert state(m) == "Switch on disabled"
