"""Expedited SDO frames (CiA 301 §7.2.4.3) and the abort-code texts.

The drives' set-up goes through canopen's client (:mod:`stoftsmc_drivers.cia402.od_client`) and the
simulated drive answers with canopen's server (:mod:`stoftsmc_drivers.cia402.eds`); these helpers build
and read single expedited frames for the tests that look at the bus, and name abort codes in
the master's error messages.
"""

from __future__ import annotations

import struct

SDO = struct.Struct("<BHB4s")     # command byte, index, sub-index, data

# Command bytes. Download = write to the server, upload = read from it.
CCS_DOWNLOAD = 0x20               # client: initiate download (+ n<<2 | e | s)
CCS_UPLOAD = 0x40                 # client: initiate upload
SCS_DOWNLOAD_OK = 0x60            # server: initiate download response
SCS_UPLOAD = 0x40                 # server: initiate upload response (+ n<<2 | e | s)
CS_ABORT = 0x80

ABORT = {
    0x05040000: "SDO protocol timed out",
    0x05040001: "client/server command specifier not valid or unknown",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write only object",
    0x06010002: "attempt to write a read only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "the number and length of the objects to be mapped would exceed PDO length",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06090011: "sub-index does not exist",
    0x06090030: "invalid value for parameter (download only)",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x08000000: "general error",
    0x08000022: "data cannot be transferred or stored because of the present device state",
}


def abort_text(code: int) -> str:
    return f"abort 0x{code:08X} {ABORT.get(code, 'unknown abort code')}"


def download_request(index: int, sub: int, data: bytes) -> bytes:
    """Expedited write of 1-4 bytes: command 0x2F/0x2B/0x27/0x23."""
    n = 4 - len(data)
    return SDO.pack(CCS_DOWNLOAD | (n << 2) | 0x03, index, sub, data.ljust(4, b"\0"))


def upload_request(index: int, sub: int) -> bytes:
    return SDO.pack(CCS_UPLOAD, index, sub, b"\0\0\0\0")


def download_response(index: int, sub: int) -> bytes:
    return SDO.pack(SCS_DOWNLOAD_OK, index, sub, b"\0\0\0\0")


def upload_response(index: int, sub: int, data: bytes) -> bytes:
    n = 4 - len(data)
    return SDO.pack(SCS_UPLOAD | (n << 2) | 0x03, index, sub, data.ljust(4, b"\0"))


def abort(index: int, sub: int, code: int) -> bytes:
    return SDO.pack(CS_ABORT, index, sub, struct.pack("<I", code))


def parse(data: bytes) -> tuple[int, int, int, bytes] | None:
    """(command byte, index, sub, 4 data bytes), or None if the frame is not 8 bytes."""
    if len(data) != 8:
        return None
    return SDO.unpack(data)


def expedited_payload(cmd: int, data4: bytes) -> bytes | None:
    """The 1-4 data bytes of an expedited transfer, or None if ``cmd`` is not expedited with size."""
    if cmd & 0x03 != 0x03:
        return None
    return data4[: 4 - ((cmd >> 2) & 0x03)]
