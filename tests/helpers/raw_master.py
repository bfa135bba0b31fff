"""A CANopen master written from CiA 301/402 alone: python-can frames and this file's own literals.

No code of the project's drivers: COB-IDs 0x000 (NMT), 0x080 (SYNC), 0x200+n (RPDO1),
0x600+n / 0x580+n (SDO), expedited SDO command specifiers from CiA 301 §7.2.4.3.
Used to show that the simulated drive answers any master, not only ours. Holds no tests.
"""

from __future__ import annotations

import struct
import time

import can

WAIT_S = 30.0                 # bound for an answer that must come (a loaded host can stall a thread)
# CiA 301 SDO: client initiate download, expedited with size, by data length; upload request
DOWNLOAD_CS = {1: 0x2F, 2: 0x2B, 4: 0x23}
UPLOAD_REQUEST = 0x40
DOWNLOAD_RESPONSE = 0x60
ABORT = 0x80
# server initiate upload response, expedited with size -> data length
UPLOAD_CS = {0x4F: 1, 0x4B: 2, 0x47: 3, 0x43: 4}


class SdoAbort(Exception):
    def __init__(self, code: int):
        super().__init__(f"SDO abort 0x{code:08X}")
        self.code = code


class RawMaster:
    """One channel's master: sends frames, collects what the drives send."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.seen: list[can.Message] = []        # every frame received, in order

    def send(self, cob: int, data: bytes = b"") -> None:
        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def wait_for(self, cob: int) -> can.Message:
        """The next frame with identifier ``cob`` (others are kept in ``seen``)."""
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.5)
            if msg is None:
                continue
            self.seen.append(msg)
            if msg.arbitration_id == cob:
                return msg
        raise AssertionError(f"no frame 0x{cob:03X} within {WAIT_S} s")

    def drain(self, quiet_s: float = 0.2) -> None:
        """Collect into ``seen`` until the bus has been quiet for ``quiet_s``."""
        while (msg := self.bus.recv(quiet_s)) is not None:
            self.seen.append(msg)

    def _sdo(self, node: int, request: bytes) -> bytes:
        self.send(0x600 + node, request)
        data = bytes(self.wait_for(0x580 + node).data)
        assert data[1:4] == request[1:4], f"SDO answer for another object: {data.hex()}"
        if data[0] == ABORT:
            raise SdoAbort(int.from_bytes(data[4:8], "little"))
        return data

    def download(self, node: int, index: int, sub: int, value: int, size: int) -> None:
        """Expedited SDO download of ``value`` as a ``size``-byte little-endian integer."""
        raw = (value & (1 << 8 * size) - 1).to_bytes(size, "little")
        data = self._sdo(node, bytes([DOWNLOAD_CS[size]]) + struct.pack("<HB", index, sub) + raw.ljust(4, b"\0"))
        assert data[0] == DOWNLOAD_RESPONSE, f"download 0x{index:04X}:{sub}: answer 0x{data[0]:02X}"

    def upload(self, node: int, index: int, sub: int = 0, signed: bool = False) -> int:
        """Expedited SDO upload -> the value."""
        data = self._sdo(node, bytes([UPLOAD_REQUEST]) + struct.pack("<HB", index, sub) + bytes(4))
        assert data[0] in UPLOAD_CS, f"upload 0x{index:04X}:{sub}: answer 0x{data[0]:02X}"
        return int.from_bytes(data[4:4 + UPLOAD_CS[data[0]]], "little", signed=signed)

    def nmt(self, command: int, node: int = 0) -> None:
        self.send(0x000, bytes([command, node]))

    def sync(self) -> None:
        self.send(0x080)
