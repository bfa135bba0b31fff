"""CANopen CiA 301 / CiA 402 constants and frame layouts used on the per-tick path.

Everything here is a plain constant or a pure function; the byte layouts are
precompiled :class:`struct.Struct` objects so the 1 kHz path never parses a
format string. All multi-byte CANopen values are little-endian (CiA 301 §7.1).

PDO layout used by this project (one RPDO and two TPDOs per drive), the usual CSx set-up:

========  ============  =====================================================  =================
RPDO1     0x200 + node  0x6040 controlword (u16), 0x6071 target torque (i16 ‰)  every SYNC
TPDO1     0x180 + node  0x6064 position actual (i32), 0x606C velocity (i32)     every SYNC
TPDO2     0x280 + node  0x6041 statusword (u16)                                 on change (0xFF),
                                                                                 inhibit 0x1801:03
TPDO3     0x380 + node  0x60E4:01 additional position actual (i32, motor        every SYNC, with
                        encoder counts)                                         ``feedback: dual``
========  ============  =====================================================  =================

Position + velocity fill one 8-byte frame, the per-tick feedback; the
statusword changes only with the drive's state, so it travels event-driven
(``bus.cia402.statusword: on_change``, the default: SYNC + RPDO1 + TPDO1 per drive,
7 frames per tick for three drives). ``bus.cia402.statusword: every_sync`` sends
TPDO2 every SYNC as well (10 frames for three drives). With ``bus.cia402.feedback: dual`` (the
default) a dual-encoder drive reports its second encoder, the motor's, in TPDO3 every SYNC: one
more 4-byte frame per drive (10 frames per tick for three drives on change). A drive also sends
the event-driven TPDO2 once on entering NMT Operational, so the master has
a current statusword from the start.
"""

from __future__ import annotations

import struct
from enum import IntEnum

# --------------------------------------------------------------- COB-IDs (CiA 301 §7.3.3, predefined connection set)
NMT_ID = 0x000
SYNC_ID = 0x080
EMCY_BASE = 0x080
TPDO1_BASE = 0x180
TPDO2_BASE = 0x280
TPDO3_BASE = 0x380
TPDO4_BASE = 0x480
RPDO1_BASE = 0x200
RPDO2_BASE = 0x300
RPDO3_BASE = 0x400
RPDO4_BASE = 0x500
SDO_TX_BASE = 0x580       # server (drive) -> client (master)
SDO_RX_BASE = 0x600       # client -> server
HEARTBEAT_BASE = 0x700

# --------------------------------------------------------------- object dictionary indices
OD_DEVICE_TYPE = 0x1000             # u32; low 16 bits 0x0192 = CiA 402 device profile
OD_ERROR_REGISTER = 0x1001          # u8
OD_HEARTBEAT_CONSUMER = 0x1016      # u32 array: (node << 16) | time_ms
OD_HEARTBEAT_PRODUCER = 0x1017      # u16 ms
OD_RPDO_COMM = 0x1400               # +n for RPDO n+1; sub1 COB-ID, sub2 transmission type
OD_RPDO_MAP = 0x1600
OD_TPDO_COMM = 0x1800
OD_TPDO_MAP = 0x1A00
OD_ABORT_CONNECTION = 0x6007        # i16 abort connection option code
OD_ERROR_CODE = 0x603F              # u16 last error code
OD_CONTROLWORD = 0x6040             # u16
OD_STATUSWORD = 0x6041              # u16
OD_QUICK_STOP_OPTION = 0x605A       # i16
OD_FAULT_REACTION = 0x605E          # i16
OD_MODES_OF_OPERATION = 0x6060      # i8
OD_MODES_DISPLAY = 0x6061           # i8
OD_POSITION_ACTUAL = 0x6064         # i32 counts
OD_VELOCITY_ACTUAL = 0x606C         # i32 counts/s
OD_TARGET_TORQUE = 0x6071           # i16 ‰ of 0x6076
OD_MAX_TORQUE = 0x6072              # u16 ‰ of 0x6076
OD_RATED_TORQUE = 0x6076            # u32 mN·m
OD_TORQUE_ACTUAL = 0x6077           # i16 ‰ of 0x6076
OD_ADDITIONAL_POSITION = 0x60E4     # i32 array; sub 1: the second (motor) encoder's position, its own counts

PROFILE_402 = 0x0192
MODE_CST = 10                       # cyclic synchronous torque (CiA 402 0x6060)
COB_ID_INVALID = 0x8000_0000        # bit 31 of a PDO COB-ID: PDO does not exist / disabled
TRANSMISSION_EVERY_SYNC = 1         # 0x1400/0x1800 sub2: synchronous, every SYNC
TRANSMISSION_EVENT_VENDOR = 254     # 0x1800 sub2: event-driven, manufacturer-specific event
TRANSMISSION_EVENT_PROFILE = 255    # 0x1800 sub2: event-driven, device-profile event (402: mapped value changed)
TPDO_INHIBIT_UNIT_S = 100e-6        # 0x1800 sub3 inhibit time counts 100 µs


def mapping(index: int, sub: int, bits: int) -> int:
    """A PDO mapping entry (CiA 301 §7.4.8.2, objects 0x1600/0x1A00): index·2^16 | sub·2^8 | length in bits."""
    return (index << 16) | (sub << 8) | bits


RPDO1_MAP = (mapping(OD_CONTROLWORD, 0, 16), mapping(OD_TARGET_TORQUE, 0, 16))
TPDO1_MAP = (mapping(OD_POSITION_ACTUAL, 0, 32), mapping(OD_VELOCITY_ACTUAL, 0, 32))
TPDO2_MAP = (mapping(OD_STATUSWORD, 0, 16),)
TPDO3_MAP = (mapping(OD_ADDITIONAL_POSITION, 1, 32),)

RPDO1 = struct.Struct("<Hh")        # controlword, target torque ‰
TPDO1 = struct.Struct("<ii")        # position actual (counts), velocity actual (counts/s)
TPDO2 = struct.Struct("<H")         # statusword
TPDO3 = struct.Struct("<i")         # additional position actual 0x60E4:01 (motor encoder counts)
EMCY = struct.Struct("<HB5s")       # error code, error register (0x1001), manufacturer-specific
NMT = struct.Struct("<BB")          # command specifier, node id (0 = all)

# --------------------------------------------------------------- NMT (CiA 301 §7.2.8.3.1) and heartbeat states


class NmtCommand(IntEnum):
    START = 0x01
    STOP = 0x02
    PRE_OPERATIONAL = 0x80
    RESET_NODE = 0x81
    RESET_COMMUNICATION = 0x82


class NmtState(IntEnum):
    """Heartbeat byte (CiA 301 §7.2.8.3.2.1)."""

    BOOTUP = 0x00
    STOPPED = 0x04
    OPERATIONAL = 0x05
    PRE_OPERATIONAL = 0x7F


# --------------------------------------------------------------- CiA 402 power state machine (CiA 402-2 §8.1.3)


class State(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# (mask, value, state) in CiA 402 Table 30 order: the first match wins.
_STATUS_PATTERNS = (
    (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State.SWITCHED_ON),
    (0x6F, 0x27, State.OPERATION_ENABLED),
    (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, State.FAULT),
)

# Canonical statusword bits 0-6 per state, as a drive reports them (bit 4 voltage enabled where powered).
STATUS_BITS = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0031,
    State.SWITCHED_ON: 0x0033,
    State.OPERATION_ENABLED: 0x0037,
    State.QUICK_STOP_ACTIVE: 0x0017,
    State.FAULT_REACTION_ACTIVE: 0x001F,
    State.FAULT: 0x0008,
}
SW_WARNING = 0x0080           # bit 7
SW_REMOTE = 0x0200            # bit 9: controlword is processed
SW_FOLLOWING = 0x1000         # bit 12 in CSx modes: drive follows the command value


def state_of(statusword: int) -> State | None:
    """The 402 state encoded in a statusword (0x6041), or None for a pattern the table does not define."""
    for mask, value, state in _STATUS_PATTERNS:
        if statusword & mask == value:
            return state
    return None


class Cw(IntEnum):
    """Controlword (0x6040) commands, CiA 402-2 Table 28 (bits 0-3 and 7)."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007           # also "disable operation" from Operation Enabled
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080         # acts on the 0 -> 1 edge of bit 7


def next_controlword(state: State | None, previous_cw: int, target: State) -> int:
    """The controlword that moves a drive one step from ``state`` towards ``target``.

    ``target`` is OPERATION_ENABLED (enable) or SWITCH_ON_DISABLED (disable).
    Fault reset needs a rising edge of bit 7, so from FAULT this alternates
    0x0000 / 0x0080 using ``previous_cw``.
    """
    if state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
        return Cw.DISABLE_VOLTAGE if previous_cw & Cw.FAULT_RESET else Cw.FAULT_RESET
    if target == State.SWITCH_ON_DISABLED:
        return Cw.DISABLE_VOLTAGE
    if state in (State.SWITCH_ON_DISABLED, State.NOT_READY_TO_SWITCH_ON, None):
        return Cw.SHUTDOWN
    if state == State.READY_TO_SWITCH_ON:
        return Cw.SWITCH_ON
    if state == State.QUICK_STOP_ACTIVE:
        return Cw.DISABLE_VOLTAGE
    return Cw.ENABLE_OPERATION   # SWITCHED_ON, or holding OPERATION_ENABLED
