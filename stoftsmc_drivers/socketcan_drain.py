"""Reading a SocketCAN raw socket without a ``can.Message`` per data frame: the drive master's per-tick receive.

python-can's ``SocketcanBus.recv()`` takes a frame with ``recvmsg`` (its kernel timestamp as ancillary
data), then builds a ``Message``: most of a frame's receive cost. The master needs the identifier and
the payload of a data frame and nothing else, so :func:`socketcan_drain` reads the socket itself and
builds a ``Message`` only for the rare other frames (error, remote, extended). Use it only on a bus
opened without ``can_filters``: python-can may filter in ``recv()``, this does not.

The layout is Linux's ``struct can_frame`` / ``struct canfd_frame`` (``linux/can.h``): a 32-bit
``can_id`` with the EFF/RTR/ERR flags in its top bits, the payload length, the FD flags, two reserved
bytes, then the payload (8 bytes in a 16-byte classic frame, 64 in a 72-byte FD frame).
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Callable

import can

_HEAD = struct.Struct("=IBB2x")      # can_id, len, flags (FD frames only), __res0, __res1 / len8_dlc
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
_NOT_DATA = CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG
CAN_SFF_MASK, CAN_EFF_MASK = 0x7FF, 0x1FFFFFFF
CAN_MTU, CANFD_MTU = 16, 72
CANFD_BRS, CANFD_ESI = 0x01, 0x02


def frame_message(frame: bytes, channel: str | None) -> can.Message:
    """One raw frame as python-can's ``recv()`` returns it (receive time instead of the kernel's stamp)."""
    can_id, length, flags = _HEAD.unpack_from(frame)
    fd = len(frame) == CANFD_MTU
    ext = bool(can_id & CAN_EFF_FLAG)
    return can.Message(timestamp=time.time(), channel=channel,
                       arbitration_id=can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK), is_extended_id=ext,
                       is_remote_frame=bool(can_id & CAN_RTR_FLAG), is_error_frame=bool(can_id & CAN_ERR_FLAG),
                       is_fd=fd, bitrate_switch=fd and bool(flags & CANFD_BRS),
                       error_state_indicator=fd and bool(flags & CANFD_ESI), dlc=length,
                       data=frame[8:8 + length], check=False)


def socketcan_drain(sock: socket.socket, channel: str | None, on_data: Callable[[int, bytes], object],
                    on_other: Callable[[can.Message], object]) -> Callable[[], int]:
    """A function that hands every frame queued on ``sock`` now to ``on_data(cob, payload)`` (a data frame
    with a standard identifier) or ``on_other(msg)``, without waiting, and returns how many."""
    recv, unpack = sock.recv, _HEAD.unpack_from

    def drain() -> int:
        n = 0
        while True:
            try:
                frame = recv(CANFD_MTU, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return n
            except OSError as exc:
                raise can.CanOperationError(f"Error receiving: {exc.strerror}", exc.errno) from exc
            if len(frame) < CAN_MTU:
                continue                     # not a CAN frame: a raw CAN socket never returns one
            n += 1
            can_id, length, _ = unpack(frame)
            if can_id & _NOT_DATA:
                on_other(frame_message(frame, channel))
            else:
                on_data(can_id, frame[8:8 + length])

    return drain
