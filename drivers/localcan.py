"""``localcan``: a CAN bus between processes of one host, as a python-can interface.

No kernel CAN, no root, no broker. Each node (one ``can.Bus``) owns a slot of its channel
(see :mod:`localcan_registry`) and one Unix datagram socket; sending a frame is one
non-blocking ``sendto`` per other node, so every node and every sniffer sees every frame, in
each sender's order. A receiver whose queue is full (the kernel holds 11 datagrams per socket)
loses that datagram, as a CAN controller with a full receive FIFO loses frames; the sender never
waits and counts it in ``tx_dropped``. A crashed node's name vanishes with the process; the
next send to it reaps its slot. ``send_batch`` puts several frames in one datagram (one
wake-up of each receiver); receivers still get them one ``recv`` at a time, and the socket
stays readable until the last of them is returned, so ``fileno()`` works with select.

    can.Bus(interface="localcan", channel="can0", receive_own_messages=False)
    python -m can.logger -i localcan -c can0

Frame timestamps are ``time.monotonic()`` at receipt. The bus does not model arbitration or
bandwidth (check-config's bus-load model does that).
"""

from __future__ import annotations

import os
import select
import socket
import struct
import time
from collections import deque

import can
from can import BusState, CanProtocol

from .localcan_registry import SLOTS, Registry, check_channel, live_channels

_HEAD = struct.Struct("<BBxxII")  # wire version, sender slot, sender's random id, datagram number
_FRAME = struct.Struct("<IBBB")  # arbitration id, flags, dlc, data length; then the data bytes
_VERSION = 1
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = 1, 2, 4, 8, 16, 32
_MAX_BATCH = 64                  # frames per datagram: 64 * 71 bytes stays far below a page pair
_RECV_SIZE = 8192
_PEEK_NOW = socket.MSG_PEEK | socket.MSG_DONTWAIT
# SocketCAN's report of a controller whose receive queue overflowed (linux/can/error.h).
_CAN_ERR_CRTL, _CAN_ERR_CRTL_RX_OVERFLOW = 0x004, 0x01


def _encode(msg: can.Message) -> bytes:
    flags = ((_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
             | (_ERR if msg.is_error_frame else 0) | (_FD if msg.is_fd else 0)
             | (_BRS if msg.bitrate_switch else 0) | (_ESI if msg.error_state_indicator else 0))
    data = b"" if msg.is_remote_frame else bytes(msg.data)
    return _FRAME.pack(msg.arbitration_id, flags, msg.dlc, len(data)) + data


class LocalCanBus(can.BusABC):
    """One node on a localcan channel. ``fd=False`` refuses to send CAN FD frames (a classic controller)."""

    def __init__(self, channel: str = "can0", can_filters=None, receive_own_messages: bool = False,
                 fd: bool = True, **kwargs) -> None:
        try:
            self._registry = Registry(check_channel(channel))
        except (OSError, ValueError) as exc:
            raise can.CanInitializationError(str(exc)) from exc
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        try:
            self._slot = self._registry.join(self._sock)
        except OSError as exc:
            self._sock.close()
            self._registry.close()
            raise can.CanInitializationError(str(exc)) from exc
        self.channel = channel
        self.channel_info = f"localcan channel {channel} (slot {self._slot})"
        self._echo = bool(receive_own_messages)
        self._fd = bool(fd)
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        self._nonce = int.from_bytes(os.urandom(4), "little")
        self._seq = 0
        self._last = [(-1, 0)] * SLOTS   # per sender slot: (its id, last datagram number) seen
        self._gen = -1
        self._targets: tuple[tuple[int, bytes], ...] = ()
        self._pending: deque[can.Message] = deque()
        self._closed = False
        self.tx_dropped = 0      # datagrams a full receiver queue refused (lost for that receiver only)
        self.rx_lost = 0         # datagrams this node missed (its queue was full), each reported by an error frame
        self.rx_invalid = 0      # datagrams that were not localcan frames
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # ------------------------------------------------------------------ send
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put one frame on the bus. Never blocks (``timeout`` is accepted for the API and unused)."""
        self._check_fd(msg)
        self._send_datagram(_encode(msg))

    def send_batch(self, msgs) -> None:
        """Several frames in this order, one datagram per 64: each receiver wakes once, reads them one by one."""
        for i in range(0, len(msgs), _MAX_BATCH):
            part = msgs[i:i + _MAX_BATCH]
            for m in part:
                self._check_fd(m)
            self._send_datagram(b"".join([_encode(m) for m in part]))

    def _check_fd(self, msg: can.Message) -> None:
        if msg.is_fd and not self._fd:
            raise can.CanOperationError(f"{self.channel_info}: opened with fd=False, cannot send a CAN FD frame")

    def _send_datagram(self, frames: bytes) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.channel_info}: bus is shut down")
        self._seq = seq = (self._seq + 1) & 0xFFFFFFFF
        data = _HEAD.pack(_VERSION, self._slot, self._nonce, seq) + frames
        if self._registry.generation() != self._gen:
            self._refresh()
        sendto = self._sock.sendto
        for slot, addr in self._targets:
            try:
                sendto(data, socket.MSG_DONTWAIT, addr)
            except BlockingIOError:                 # that receiver's queue is full: it loses this one
                self.tx_dropped += 1
            except (ConnectionRefusedError, FileNotFoundError):   # that node is gone
                self._registry.reap(slot)
                self._gen = -1
            except OSError as exc:
                raise can.CanOperationError(f"{self.channel_info}: send failed: {exc}") from exc

    def _refresh(self) -> None:
        gen, bits = self._registry.members()
        addrs = self._registry.addresses
        self._targets = tuple((s, addrs[s]) for s in range(SLOTS)
                              if bits >> s & 1 and (s != self._slot or self._echo))
        self._gen = gen

    # ------------------------------------------------------------------ receive
    def _recv_internal(self, timeout: float | None):
        if self._pending:
            return self._pop(), False
        sock = self._sock
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            try:
                data = sock.recv(_RECV_SIZE, _PEEK_NOW)
            except BlockingIOError:
                wait = None if deadline is None else deadline - time.monotonic()
                if wait is not None and wait <= 0:
                    return None, False
                try:
                    ready, _, _ = select.select((sock,), (), (), wait)
                except (OSError, ValueError) as exc:
                    raise self._recv_error(exc) from exc
                if not ready:
                    return None, False
                continue
            except OSError as exc:
                raise self._recv_error(exc) from exc
            if self._parse(data, time.monotonic()):
                return self._pop(), False
            sock.recv(1, socket.MSG_DONTWAIT)          # not ours: discard

    def _pop(self) -> can.Message:
        msg = self._pending.popleft()
        if not self._pending:
            self._sock.recv(1, socket.MSG_DONTWAIT)    # last frame of its datagram: now take it off
        return msg

    def _parse(self, data: bytes, t: float) -> bool:
        if len(data) < _HEAD.size or data[0] != _VERSION:
            self.rx_invalid += 1
            return False
        _, slot, nonce, seq = _HEAD.unpack_from(data)
        own = slot == self._slot
        out, off, end, size, ch = self._pending, _HEAD.size, len(data), _FRAME.size, self.channel
        last_nonce, last_seq = self._last[slot % SLOTS]
        self._last[slot % SLOTS] = (nonce, seq)
        if last_nonce == nonce and seq != (last_seq + 1) & 0xFFFFFFFF:
            self.rx_lost += (seq - last_seq - 1) & 0xFFFFFFFF
            out.append(can.Message(timestamp=t, arbitration_id=_CAN_ERR_CRTL, is_extended_id=False,
                                   is_error_frame=True, dlc=8, data=bytes((0, _CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0)),
                                   channel=ch))
        while off + size <= end:
            cob, flags, dlc, n = _FRAME.unpack_from(data, off)
            off += size
            out.append(can.Message(
                timestamp=t, arbitration_id=cob, is_extended_id=bool(flags & _EXT),
                is_remote_frame=bool(flags & _RTR), is_error_frame=bool(flags & _ERR),
                is_fd=bool(flags & _FD), bitrate_switch=bool(flags & _BRS),
                error_state_indicator=bool(flags & _ESI), dlc=dlc, data=data[off:off + n],
                channel=ch, is_rx=not own))
            off += n
        if not out:
            self.rx_invalid += 1
        return bool(out)

    def _recv_error(self, exc: Exception) -> can.CanOperationError:
        return can.CanOperationError(f"{self.channel_info}: receive failed: {exc}")

    # ------------------------------------------------------------------ python-can API
    def fileno(self) -> int:
        return self._sock.fileno()

    @property
    def state(self) -> BusState:
        return BusState.ERROR if self._closed else BusState.ACTIVE

    @state.setter
    def state(self, new_state: BusState) -> None:
        raise NotImplementedError("localcan has no passive or listen-only mode")

    def shutdown(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._registry.leave(self._slot)
            finally:
                self._sock.close()
                self._registry.close()
        super().shutdown()

    @staticmethod
    def _detect_available_configs():
        return [{"interface": "localcan", "channel": ch} for ch in live_channels()]
