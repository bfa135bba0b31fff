"""The drive master's SocketCAN read, on this host's kernel (no CAN in it): a SOCK_SEQPACKET pair carries
frames laid out as linux/can.h's ``struct can_frame`` (16 bytes) and ``struct canfd_frame`` (72), built here
from the header's own numbers, one frame per datagram as a CAN_RAW socket returns them. The guest suite
reads a real vcan bus through the same function (tests/vcan)."""

from __future__ import annotations

import socket
import struct

import pytest

from stoftsmc_drivers.socketcan_drain import socketcan_drain


def _classic(can_id: int, data: bytes) -> bytes:
    return struct.pack("<IB3x", can_id, len(data)) + data.ljust(8, b"\0")


def _fd(can_id: int, data: bytes, flags: int) -> bytes:
    return struct.pack("<IBB2x", can_id, len(data), flags) + data.ljust(64, b"\0")


@pytest.fixture
def pair():
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    yield a, b
    a.close()
    b.close()


def test_data_frames_come_as_id_and_payload_others_as_messages_in_order(pair):
    tx, rx = pair
    frames = [_classic(0x181, b"\x01\x02\x03\x04\x05\x06\x07\x08"),
              _classic(0x80000000 | 0x18FF0001, b"\xAA"),        # CAN_EFF_FLAG: 29-bit identifier
              _classic(0x40000000 | 0x701, b""),                 # CAN_RTR_FLAG
              _classic(0x20000000 | 0x004, bytes([0, 0x01, 0, 0, 0, 0, 0, 0])),   # CAN_ERR_FLAG, RX overflow
              _fd(0x281, bytes(range(12)), 0x01),                 # an FD data frame, bit rate switch
              _classic(0x000, b"\x80\x00")]                       # NMT
    for f in frames:
        tx.send(f)
    got: list = []
    drain = socketcan_drain(rx, "vcan0", lambda cob, data: got.append((cob, bytes(data))), got.append)
    assert drain() == 6
    assert got[0] == (0x181, b"\x01\x02\x03\x04\x05\x06\x07\x08")
    ext, rtr, err = got[1], got[2], got[3]
    assert (ext.arbitration_id, ext.is_extended_id, bytes(ext.data), ext.is_fd) == (0x18FF0001, True, b"\xAA", False)
    assert (rtr.arbitration_id, rtr.is_remote_frame, rtr.is_extended_id) == (0x701, True, False)
    assert (err.arbitration_id, err.is_error_frame, err.data[1], err.channel) == (0x004, True, 0x01, "vcan0")
    assert got[4] == (0x281, bytes(range(12))) and got[5] == (0x000, b"\x80\x00")
    assert drain() == 0                   # nothing queued: returns at once


def test_an_extended_fd_frame_keeps_its_fd_flags(pair):
    tx, rx = pair
    tx.send(_fd(0x80000000 | 0x1234567, b"\x01\x02", 0x03))    # extended FD frame, BRS and ESI
    got: list = []
    assert socketcan_drain(rx, None, lambda *a: got.append(a), got.append)() == 1
    m = got[0]
    assert (m.arbitration_id, m.is_fd, m.bitrate_switch, m.error_state_indicator, bytes(m.data)) == \
        (0x1234567, True, True, True, b"\x01\x02")
