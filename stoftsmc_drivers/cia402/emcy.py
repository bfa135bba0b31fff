"""EMCY messages (CiA 301 §7.2.7, COB-ID 0x080 + node): decoding and the error-code names we print.

The master turns each into a protocol-neutral drive event (:class:`~stoftsmc_drivers.master_base.DriveEvent`).

Byte layout: error code (u16, CiA 301 Table 21 / CiA 402 Table 10), error
register (u8, object 0x1001), five manufacturer-specific bytes.
"""

from __future__ import annotations

from . import frames as cia402

# The codes a 402 servo drive typically sends; unknown codes fall back to their class (high byte).
CODES = {
    0x0000: "error reset or no error",
    0x1000: "generic error",
    0x2310: "continuous over-current",
    0x2320: "short circuit at outputs",
    0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage",
    0x4210: "excess temperature device",
    0x4310: "excess temperature drive",
    0x5530: "data storage (non-volatile memory)",
    0x7121: "motor blocked",
    0x7305: "incremental sensor 1 fault",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard error or heartbeat error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed due to length error",
    0x8220: "PDO length exceeded",
    0x8611: "following error",
    0xFF00: "device specific",
}
CLASSES = {
    0x10: "generic", 0x20: "current", 0x21: "current, device input side", 0x22: "current inside the device",
    0x23: "current, device output side", 0x30: "voltage", 0x40: "temperature", 0x50: "device hardware",
    0x60: "device software", 0x70: "additional modules", 0x80: "monitoring/communication",
    0x81: "communication", 0x82: "protocol error", 0x86: "control", 0x90: "external error",
    0xF0: "additional functions", 0xFF: "device specific",
}


def describe_code(code: int) -> str:
    if code in CODES:
        return CODES[code]
    return f"{CLASSES.get(code >> 8, CLASSES.get((code >> 8) & 0xF0, 'unknown class'))} error"


def decode(data: bytes) -> tuple[int, int, bytes] | None:
    """(error code, error register, vendor bytes), or None when the frame is not 8 bytes."""
    if len(data) != 8:
        return None
    return cia402.EMCY.unpack(data)


def encode(code: int, register: int, vendor: bytes = b"\0\0\0\0\0") -> bytes:
    return cia402.EMCY.pack(code & 0xFFFF, register & 0xFF, vendor[:5].ljust(5, b"\0"))
