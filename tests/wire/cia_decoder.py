"""An independent CANopen decoder for the tests: CiA 301 (communication) and CiA 402 (drives).

Written from the standards' tables with its own literals; it imports nothing from the
project's drivers, so a test that decodes the project's frames with it checks the
project against the standard, not against itself. Frames are ``(cob_id, data)``.

Sources, by table:
- COB-IDs: CiA 301 §7.3.3 predefined connection set (function code << 7 | node id).
- NMT: CiA 301 §7.2.8.3.1 command specifiers; heartbeat states §7.2.8.3.2.
- SDO: CiA 301 §7.2.4.3 command specifiers (bits 7-5), expedited bits n/e/s; abort codes Table 22.
- EMCY: CiA 301 §7.2.7.3.1: error code (u16), error register (u8), 5 manufacturer bytes.
- Controlword commands: CiA 402-2 Table 28; statusword states: CiA 402-2 Table 30.
- PDO mapping entries: CiA 301 §7.4.8.2 (index << 16 | sub << 8 | bit length).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

# (first COB-ID, service) for node ids 1..127 at first + id; NMT and SYNC are single identifiers.
SERVICES = (
    (0x080, "EMCY"), (0x180, "TPDO1"), (0x200, "RPDO1"), (0x280, "TPDO2"), (0x300, "RPDO2"),
    (0x380, "TPDO3"), (0x400, "RPDO3"), (0x480, "TPDO4"), (0x500, "RPDO4"), (0x580, "SDO_TX"),
    (0x600, "SDO_RX"), (0x700, "HEARTBEAT"),
)


def service(cob_id: int) -> tuple[str, int]:
    """(service, node id) of an 11-bit identifier; ("UNKNOWN", cob_id) outside the predefined set."""
    if cob_id == 0x000:
        return "NMT", 0
    if cob_id == 0x080:
        return "SYNC", 0
    for base, name in SERVICES:
        if base + 1 <= cob_id <= base + 0x7F:
            return name, cob_id - base
    return "UNKNOWN", cob_id


NMT_COMMANDS = {0x01: "start", 0x02: "stop", 0x80: "enter pre-operational", 0x81: "reset node",
                0x82: "reset communication"}
HEARTBEAT_STATES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}


def nmt(data: bytes) -> tuple[str, int]:
    """(command, node id; 0 = all nodes) of an NMT frame."""
    assert len(data) == 2, f"NMT frame of {len(data)} bytes, expected 2"
    return NMT_COMMANDS[data[0]], data[1]


def heartbeat(data: bytes) -> str:
    assert len(data) == 1, f"heartbeat of {len(data)} bytes, expected 1"
    return HEARTBEAT_STATES[data[0] & 0x7F]        # bit 7: toggle of node guarding, not a state


def sync_counter(data: bytes) -> int | None:
    """The SYNC's counter (1..0x1019), or None for a SYNC without one (0 bytes)."""
    assert len(data) in (0, 1), f"SYNC of {len(data)} bytes, expected 0 or 1"
    return data[0] if data else None


def emcy(data: bytes) -> tuple[int, int, bytes]:
    """(error code, error register, manufacturer bytes); code 0x0000 is "error reset / no error"."""
    assert len(data) == 8, f"EMCY of {len(data)} bytes, expected 8"
    return data[0] | data[1] << 8, data[2], bytes(data[3:8])


# ---------------------------------------------------------------------- SDO

# CiA 301 Table 22 (a selection: the codes a drive set-up can meet)
ABORT_CODES = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "number and length of mapped objects exceed PDO length",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "... because of local control",
    0x08000022: "... because of the present device state",
}
# command specifier = bits 7..5 of byte 0
CLIENT_CS = {0: "download segment", 1: "initiate download", 2: "initiate upload", 3: "upload segment",
             4: "abort", 5: "block upload", 6: "block download"}
SERVER_CS = {0: "upload segment", 1: "download segment", 2: "initiate upload", 3: "initiate download",
             4: "abort", 5: "block download", 6: "block upload"}


@dataclass(frozen=True)
class Sdo:
    """One SDO frame. ``index``/``sub`` for initiate and abort frames; ``value`` for expedited ones."""

    direction: str               # "request" (client -> server, 0x600 + id) or "response" (0x580 + id)
    command: str
    index: int | None = None
    sub: int | None = None
    value: bytes | None = None   # expedited payload, its real length (4 - n bytes)
    abort: int | None = None


def sdo(cob_id: int, data: bytes) -> Sdo:
    kind, _node = service(cob_id)
    assert kind in ("SDO_RX", "SDO_TX"), f"0x{cob_id:03X} is not an SDO identifier"
    assert len(data) == 8, f"SDO frame of {len(data)} bytes, expected 8"
    request = kind == "SDO_RX"
    cs = data[0] >> 5
    command = (CLIENT_CS if request else SERVER_CS)[cs]
    direction = "request" if request else "response"
    if command in ("download segment", "upload segment"):
        return Sdo(direction, command)
    index, sub = data[1] | data[2] << 8, data[3]
    if command == "abort":
        return Sdo(direction, command, index, sub, abort=struct.unpack_from("<I", data, 4)[0])
    expedited = bool(data[0] & 0x02) and command in ("initiate download", "initiate upload") and (
        request == (command == "initiate download"))    # data travels in the download request, upload response
    value = None
    if expedited:
        size = 4 - ((data[0] >> 2) & 0x03) if data[0] & 0x01 else 4
        value = bytes(data[4:4 + size])
    return Sdo(direction, command, index, sub, value)


# ---------------------------------------------------------------------- CiA 402 words

# Table 28: (mask, pattern, command), checked in this order (bit 7 = fault reset, an edge: see controlword())
CW_COMMANDS = (
    (0x008F, 0x000F, "enable operation"),      # 0xxx 1111 (switch on + enable operation)
    (0x008F, 0x0007, "switch on"),             # 0xxx 0111 (also "disable operation")
    (0x0087, 0x0006, "shutdown"),              # 0xxx x110
    (0x0086, 0x0002, "quick stop"),            # 0xxx x01x
    (0x0082, 0x0000, "disable voltage"),       # 0xxx xx0x
)
SHUTDOWN, SWITCH_ON, ENABLE_OPERATION, DISABLE_VOLTAGE, QUICK_STOP, FAULT_RESET = (
    0x0006, 0x0007, 0x000F, 0x0000, 0x0002, 0x0080)


def controlword(cw: int, previous: int | None = None) -> str:
    """The command a controlword gives; "fault reset" on bit 7's 0 -> 1 edge (needs ``previous``)."""
    if cw & 0x0080:
        return "fault reset" if previous is not None and not previous & 0x0080 else "fault reset held"
    for mask, pattern, name in CW_COMMANDS:
        if cw & mask == pattern:
            return name
    raise AssertionError(f"controlword 0x{cw:04X}: no command of CiA 402 Table 28")


# Table 30 (bits 0-3, 5, 6): mask 0x004F or 0x006F
SW_STATES = (
    (0x004F, 0x0000, "Not ready to switch on"),
    (0x004F, 0x0040, "Switch on disabled"),
    (0x006F, 0x0021, "Ready to switch on"),
    (0x006F, 0x0023, "Switched on"),
    (0x006F, 0x0027, "Operation enabled"),
    (0x006F, 0x0007, "Quick stop active"),
    (0x004F, 0x000F, "Fault reaction active"),
    (0x004F, 0x0008, "Fault"),
)


def statusword(sw: int) -> str | None:
    """The power state a statusword reports, or None for a bit pattern Table 30 does not define."""
    for mask, pattern, name in SW_STATES:
        if sw & mask == pattern:
            return name
    return None


# ---------------------------------------------------------------------- PDOs from the SDO set-up

# data type of the CiA 402 objects a CSx drive maps: struct code by index
# 0x60E4 additional position actual value (CiA 402-2): an array of INTEGER32, one per extra encoder
OBJECT_TYPES = {0x6040: "H", 0x6041: "H", 0x6060: "b", 0x6061: "b", 0x6064: "i", 0x606C: "i",
                0x6071: "h", 0x6072: "H", 0x6077: "h", 0x6076: "I", 0x60E4: "i"}
OBJECT_NAMES = {0x6040: "controlword", 0x6041: "statusword", 0x6060: "modes of operation",
                0x6061: "modes display", 0x6064: "position actual", 0x606C: "velocity actual",
                0x6071: "target torque", 0x6077: "torque actual", 0x60E4: "additional position actual"}


@dataclass
class NodeDictionary:
    """What the SDO downloads seen on the bus wrote into one node: {(index, sub): bytes}."""

    written: dict[tuple[int, int], bytes] = field(default_factory=dict)

    def u(self, index: int, sub: int) -> int | None:
        raw = self.written.get((index, sub))
        return None if raw is None else int.from_bytes(raw, "little")

    def pdo_subs(self, name: str) -> list[tuple[int, int]]:
        """[(object index, sub-index) per entry] of ``name`` as the set-up left it."""
        n = int(name[4]) - 1
        mapping = 0x1600 + n if name.startswith("R") else 0x1A00 + n
        count = self.u(mapping, 0) or 0
        return [((e >> 16), (e >> 8) & 0xFF) for e in (self.u(mapping, i + 1) or 0 for i in range(count))]

    def pdo(self, name: str) -> tuple[int, list[int]]:
        """(COB-ID, [object index per entry]) of ``name`` ("RPDO1".."TPDO4") as the set-up left it."""
        n = int(name[4]) - 1
        comm, mapping = (0x1400 + n, 0x1600 + n) if name.startswith("R") else (0x1800 + n, 0x1A00 + n)
        cob = self.u(comm, 1)
        count = self.u(mapping, 0)
        assert cob is not None and count is not None, f"{name}: never configured over SDO"
        assert not cob & 0x8000_0000, f"{name}: left invalid (COB-ID 0x{cob:08X})"
        entries = [self.u(mapping, i + 1) for i in range(count)]
        objs = []
        for e in entries:
            assert e is not None
            index, bits = e >> 16, e & 0xFF
            assert struct.calcsize("<" + OBJECT_TYPES[index]) * 8 == bits, f"{name}: 0x{index:04X} is not {bits} bits"
            objs.append(index)
        return cob & 0x7FF, objs

    def decode_pdo(self, name: str, data: bytes) -> dict[int, int]:
        """{object index: value} of one PDO frame under the mapping the set-up wrote."""
        _cob, objs = self.pdo(name)
        fmt = "<" + "".join(OBJECT_TYPES[i] for i in objs)
        assert len(data) == struct.calcsize(fmt), f"{name}: {len(data)} bytes, mapping says {struct.calcsize(fmt)}"
        return dict(zip(objs, struct.unpack(fmt, data)))


def replay_sdo(frames, node: int) -> tuple[NodeDictionary, list[tuple[Sdo, Sdo | None]]]:
    """The expedited downloads to ``node`` each confirmed by the server, and every (request, answer) pair.

    A download counts only when the server answered it with an initiate-download response for
    the same object. Answers are paired by object, not by position: a listener on the bus may
    receive two senders' frames in either order, even an answer before its request
    (``None``: a request never answered).
    """
    od, pending, early, pairs = NodeDictionary(), [], [], []

    def pair(q: Sdo, a: Sdo) -> None:
        pairs.append((q, a))
        if q.command == a.command == "initiate download" and q.value is not None:
            od.written[(q.index, q.sub)] = q.value

    for cob, data in frames:
        if cob == 0x600 + node:
            q = sdo(cob, data)
            if q.index is None:
                continue
            a = next((x for x in early if (x.index, x.sub) == (q.index, q.sub)), None)
            if a is None:
                pending.append(q)
            else:
                early.remove(a)
                pair(q, a)
        elif cob == 0x580 + node:
            a = sdo(cob, data)
            if a.index is None:
                continue
            q = next((p for p in pending if (p.index, p.sub) == (a.index, a.sub)), None)
            if q is None:
                early.append(a)
            else:
                pending.remove(q)
                pair(q, a)
    return od, pairs + [(q, None) for q in pending]
