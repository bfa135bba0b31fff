"""Frame layouts, 402 state machine, unit scaling: byte fixtures and round trips (CiA 301 / CiA 402)."""

from __future__ import annotations

import math

import pytest

from stoftsmc_daemon.config import DriveConfig
from stoftsmc_drivers.cia402 import emcy, sdo
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402.frames import Cw, State, next_controlword, state_of
from stoftsmc_drivers.cia402.sdo_setup import setup_writes
from stoftsmc_drivers.units import JointScaling
from tests.helpers.drive_rig import make_config


def drive(**kw) -> DriveConfig:
    base = dict(joint=0, channel="can0", node_id=1, counts_per_rev=2**19, direction=1, offset_counts=0,
                gear_ratio=101.0, torque_constant=0.11, efficiency=0.9, rated_torque=0.5, current_limit=20.0)
    base.update(kw)
    joint = base.pop("joint")      # a drive's joint is its place in bus.drives, not a key
    d = DriveConfig(**base)
    d._joint = joint
    return d


# ---------------------------------------------------------------- PDO bytes (little-endian, CiA 301 §7.1)
def test_rpdo1_controlword_and_target_torque_bytes():
    # 0x6040 = 0x000F enable operation, 0x6071 = -250 ‰ (0xFF06)
    assert c.RPDO1.pack(0x000F, -250) == bytes.fromhex("0f0006ff")
    assert c.RPDO1.unpack(bytes.fromhex("0f0006ff")) == (0x000F, -250)


def test_tpdo1_position_and_velocity_bytes():
    # 0x6064 = -2 counts, 0x606C = 83443 counts/s (0x000145F3): one full 8-byte frame
    assert c.TPDO1.pack(-2, 83443) == bytes.fromhex("feffffff" "f3450100")
    assert c.TPDO1.unpack(bytes.fromhex("feffffff" "f3450100")) == (-2, 83443)
    assert c.TPDO1.size == 8


def test_tpdo2_statusword_bytes():
    # 0x6041 = 0x1237 (operation enabled, remote, following)
    assert c.TPDO2.pack(0x1237) == bytes.fromhex("3712")
    assert c.TPDO2.size == 2


def test_pdo_mapping_entries():
    # CiA 301 §7.4.8.2: index << 16 | sub << 8 | bits
    assert c.RPDO1_MAP == (0x60400010, 0x60710010)
    assert c.TPDO1_MAP == (0x60640020, 0x606C0020)
    assert c.TPDO2_MAP == (0x60410010,)


def test_emcy_round_trip_and_text():
    raw = emcy.encode(0x2310, 0x03, b"\x01")
    assert raw == bytes.fromhex("102303" "0100000000")
    code, reg, vendor = emcy.decode(raw)
    assert (code, reg, vendor) == (0x2310, 0x03, b"\x01\0\0\0\0")
    assert emcy.describe_code(code) == "continuous over-current"
    assert emcy.decode(raw[:7]) is None
    assert emcy.describe_code(0x2399) == "current, device output side error"


def test_sdo_expedited_frames():
    # write 0x6060:00 = 10 (1 byte): command 0x2F
    assert sdo.download_request(0x6060, 0, bytes([10])) == bytes.fromhex("2f6060000a000000")
    # write u32 0x1017? no: u16 0x1017 = 100 -> 0x2B
    assert sdo.download_request(0x1017, 0, (100).to_bytes(2, "little"))[0] == 0x2B
    assert sdo.upload_request(0x1000, 0) == bytes.fromhex("4000100000000000")
    assert sdo.abort(0x1234, 1, 0x06020000) == bytes.fromhex("80341201" "00000206")
    resp = sdo.upload_response(0x1000, 0, (0x00020192).to_bytes(4, "little"))
    cmd, idx, sub, d4 = sdo.parse(resp)
    assert (cmd, idx, sub) == (0x43, 0x1000, 0) and sdo.expedited_payload(cmd, d4) == bytes.fromhex("92010200")
    assert sdo.parse(b"\x60") is None


def test_nmt_frame():
    assert c.NMT.pack(c.NmtCommand.START, 3) == b"\x01\x03"


# ---------------------------------------------------------------- CiA 402 statusword (Table 30) / controlword (Table 28)
@pytest.mark.parametrize("sw,state", [
    (0x0000, State.NOT_READY_TO_SWITCH_ON), (0x0040, State.SWITCH_ON_DISABLED), (0x0250, State.SWITCH_ON_DISABLED),
    (0x0231, State.READY_TO_SWITCH_ON), (0x0233, State.SWITCHED_ON), (0x1237, State.OPERATION_ENABLED),
    (0x0217, State.QUICK_STOP_ACTIVE), (0x021F, State.FAULT_REACTION_ACTIVE), (0x0208, State.FAULT),
])
def test_statusword_states(sw, state):
    assert state_of(sw) == state


def test_canonical_status_bits_decode_to_their_state():
    for st, bits in c.STATUS_BITS.items():
        assert state_of(bits | c.SW_REMOTE) == st


def test_enable_path_and_fault_reset_edge():
    path = [(State.SWITCH_ON_DISABLED, Cw.SHUTDOWN), (State.READY_TO_SWITCH_ON, Cw.SWITCH_ON),
            (State.SWITCHED_ON, Cw.ENABLE_OPERATION), (State.OPERATION_ENABLED, Cw.ENABLE_OPERATION)]
    for st, cw in path:
        assert next_controlword(st, 0, State.OPERATION_ENABLED) == cw
    # fault reset needs 0 -> 1 on bit 7
    assert next_controlword(State.FAULT, 0x0000, State.OPERATION_ENABLED) == Cw.FAULT_RESET
    assert next_controlword(State.FAULT, 0x0080, State.OPERATION_ENABLED) == Cw.DISABLE_VOLTAGE
    assert next_controlword(State.OPERATION_ENABLED, 0x0F, State.SWITCH_ON_DISABLED) == Cw.DISABLE_VOLTAGE


# ---------------------------------------------------------------- units
def test_position_round_trip_with_offset_and_direction():
    s = JointScaling.from_drive(drive(direction=-1, offset_counts=1000))
    for q in (-3.0, 0.0, 0.5, 2.9):
        assert abs(s.counts_to_rad(s.rad_to_counts(q)) - q) <= math.pi / 2**19
    assert s.rad_to_counts(0.0) == 1000
    assert s.rad_to_counts(2 * math.pi) == 1000 - 2**19


def test_torque_to_current_through_gear_efficiency_kt():
    s = JointScaling.from_drive(drive())
    i = s.joint_torque_to_current(100.0)           # 100 / (101 · 0.9 · 0.11) A
    assert i == pytest.approx(100.0 / (101 * 0.9 * 0.11))
    assert s.current_to_joint_torque(i) == pytest.approx(100.0)
    assert s.current_to_permille(i) == round(i * 0.11 / 0.5 * 1000)
    assert s.current_to_permille(1e6) == round(20.0 * 0.11 / 0.5 * 1000)   # clamped at the current limit
    assert s.max_torque_permille == 4400


def test_setup_writes_cover_the_issue_objects():
    cfg = make_config("virtual", ("a", "b"))
    writes = setup_writes(cfg.bus.drives[0], cfg.bus)
    objs = {(w.index, w.sub): w.value for w in writes}
    assert objs[(0x6060, 0)] == 10
    assert (0x6007, 0) in objs and (0x605A, 0) in objs and (0x605E, 0) in objs
    assert objs[(0x1017, 0)] == cfg.bus.heartbeat_producer_ms
    assert objs[(0x1016, 1)] == (127 << 16) | cfg.bus.heartbeat_consumer_ms
    assert objs[(0x1A00, 1)] == 0x60640020 and objs[(0x1A00, 2)] == 0x606C0020 and objs[(0x1A00, 0)] == 2
    assert objs[(0x1A01, 1)] == 0x60410010 and objs[(0x1A01, 0)] == 1 and objs[(0x1600, 2)] == 0x60710010
    assert objs[(0x1800, 2)] == 1 and objs[(0x1400, 1)] == 0x201 and objs[(0x1400, 2)] == 1
    # statusword: event-driven (0xFF, on change) with 1 ms inhibit time (0x1801:03 in 100 us)
    assert objs[(0x1801, 2)] == 0xFF and objs[(0x1801, 3)] == 10 and objs[(0x1801, 1)] == 0x281
    assert (0x1800, 3) not in objs


def _pdo_writes(writes, comm):
    return [(w.sub, w.value) for w in writes if w.index == comm]


def test_setup_writes_pdo_order_per_cia301():
    cfg = make_config("virtual", ("a", "b"))
    writes = setup_writes(cfg.bus.drives[4], cfg.bus)        # node 2 on can1
    # TPDO2: off (bit 31), mapping, transmission type, inhibit time while still off, then on
    assert _pdo_writes(writes, 0x1801) == [(1, 0x8000_0282), (2, 0xFF), (3, 10), (1, 0x282)]
    assert [(w.sub, w.value) for w in writes if w.index == 0x1A01] == [(0, 0), (1, 0x60410010), (0, 1)]
    assert _pdo_writes(writes, 0x1800) == [(1, 0x8000_0182), (2, 1), (1, 0x182)]
    assert [(w.sub, w.value) for w in writes if w.index == 0x1A00] == [(0, 0), (1, 0x60640020), (2, 0x606C0020), (0, 2)]
    i_off, i_map, i_on = (writes.index(next(w for w in writes if (w.index, w.sub, w.value) == k))
                          for k in ((0x1801, 1, 0x8000_0282), (0x1A01, 0, 1), (0x1801, 1, 0x282)))
    assert i_off < i_map < i_on


def test_setup_writes_statusword_every_sync_and_inhibit_option():
    every = make_config("virtual", ("a", "b"), cia402={"statusword": "every_sync"})
    objs = {(w.index, w.sub): w.value for w in setup_writes(every.bus.drives[0], every.bus)}
    assert objs[(0x1801, 2)] == 1 and (0x1801, 3) not in objs and objs[(0x1A01, 1)] == 0x60410010
    slow = make_config("virtual", ("a", "b"), cia402={"statusword_inhibit_ms": 2.5})
    objs = {(w.index, w.sub): w.value for w in setup_writes(slow.bus.drives[0], slow.bus)}
    assert objs[(0x1801, 3)] == 25


def test_statusword_config_values_are_checked():
    from stoftsmc_base.errors import ConfigError

    with pytest.raises(ConfigError, match=r"bus\.cia402\.statusword: expected one of on_change, every_sync"):
        make_config("virtual", ("a", "b"), cia402={"statusword": "sometimes"})
    with pytest.raises(ConfigError, match=r"bus\.cia402\.statusword_inhibit_ms: expected a multiple of 0\.1 ms"):
        make_config("virtual", ("a", "b"), cia402={"statusword_inhibit_ms": 0.25})
    assert make_config("virtual", ("a", "b")).bus.options.statusword == "on_change"
