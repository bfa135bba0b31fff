"""``localcan``: a CAN bus between processes of one host, as a python-can interface.

No kernel CAN, no root, no broker. Each node (one ``can.Bus``) owns a slot of its channel
(see :mod:`.registry`) and listens there on a Unix ``SOCK_SEQPACKET`` socket; it
connects once to every other node, so sending a frame is one non-blocking ``send`` per other
node: every node and every sniffer sees every frame, in each sender's order. A connection
holds about the sender's socket buffer (hundreds of frames); a receiver that falls that far
behind loses frames, as a CAN controller with a full receive FIFO does, and is told by a
SocketCAN RX-overflow error frame; the sender never waits (``send``'s timeout is unused) and
counts the loss in ``tx_dropped``. A node that exits or crashes closes its connections; the
next send to it reaps its slot. ``send_batch`` puts several frames in one packet (one
wake-up of each receiver); receivers still get them one ``recv`` at a time, and ``fileno()``
(an epoll descriptor) stays readable until the last of them is returned. ``drain`` hands every
queued frame to a callback instead, with no ``can.Message`` for a plain data frame: the drive
master's per-tick receive.

    can.Bus(interface="localcan", channel="can0", receive_own_messages=False)
    python -m can.logger -i localcan -c can0

Received frames follow python-can's conventions: ``timestamp`` is absolute (epoch) time at receipt,
``time.time()``, so ``can.logger`` files carry real dates; ``is_rx`` is False only for a node's own
echo (``receive_own_messages``); ``channel`` is the channel name; a lost-frames report is a SocketCAN
error frame. ``send_periodic`` is python-can's threaded cyclic sender over :meth:`send` (thread-safe).
The bus does not model arbitration or bandwidth (check-config's bus-load model does that).
"""

from __future__ import annotations

import os
import select
import socket
import struct
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

import can
from can import BusState, CanProtocol

from .registry import SLOTS, Registry, check_channel, live_channels

_HEAD = struct.Struct("<BBxxII")  # wire version, sender slot, sender's random id, packet number
_FRAME = struct.Struct("<IBBB")   # arbitration id, flags, dlc, data length; then the data bytes
_VERSION = 1
_EXT, _RTR, _ERR, _FD, _BRS, _ESI = 1, 2, 4, 8, 16, 32
_MAX_BATCH = 64
_RECV_SIZE = 8192                 # > 64 frames of 71 bytes
_PEEK_NOW = socket.MSG_PEEK | socket.MSG_DONTWAIT
_SEND = socket.MSG_DONTWAIT | socket.MSG_NOSIGNAL
_GONE = (BrokenPipeError, ConnectionResetError, ConnectionRefusedError, FileNotFoundError)
# SocketCAN's report of a controller whose receive queue overflowed (linux/can/error.h).
_CAN_ERR_CRTL, _CAN_ERR_CRTL_RX_OVERFLOW = 0x004, 0x01
_NOT_DATA = _EXT | _RTR | _ERR
# A received frame before it becomes a can.Message: (timestamp, id, flags, dlc, data, is_rx).
_Raw = tuple[float, int, int, int, bytes, bool]


def _pack(arbitration_id: int, flags: int, dlc: int, data: bytes) -> bytes:
    """One frame as the wire carries it: its header, then its data bytes."""
    return _FRAME.pack(arbitration_id, flags, dlc, len(data)) + data


def _encode(msg: can.Message) -> bytes:
    flags = ((_EXT if msg.is_extended_id else 0) | (_RTR if msg.is_remote_frame else 0)
             | (_ERR if msg.is_error_frame else 0) | (_FD if msg.is_fd else 0)
             | (_BRS if msg.bitrate_switch else 0) | (_ESI if msg.error_state_indicator else 0))
    return _pack(msg.arbitration_id, flags, msg.dlc, b"" if msg.is_remote_frame else bytes(msg.data))


class LocalCanBus(can.BusABC):
    """One node on a localcan channel. ``fd=False`` refuses to send CAN FD frames (a classic controller)."""

    def __init__(self, channel: str = "can0", can_filters: can.typechecking.CanFilters | None = None,
                 receive_own_messages: bool = False, fd: bool = True, **kwargs: object) -> None:
        try:
            self._registry = Registry(check_channel(channel))
        except (OSError, ValueError) as exc:
            raise can.CanInitializationError(str(exc)) from exc
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
        self._epoll = select.epoll()
        try:
            self._listener.setblocking(False)
            self._slot = self._registry.join(self._listener, backlog=SLOTS)
        except OSError as exc:
            self._listener.close()
            self._epoll.close()
            self._registry.close()
            raise can.CanInitializationError(str(exc)) from exc
        self._epoll.register(self._listener.fileno(), select.EPOLLIN)
        self.channel = channel
        self.channel_info = f"localcan channel {channel} (slot {self._slot})"
        self._echo = bool(receive_own_messages)
        self._fd = bool(fd)
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        self._nonce = int.from_bytes(os.urandom(4), "little")
        self._seq = 0
        self._tx_lock = threading.Lock()   # send() from several threads (a heartbeat thread, SDO clients)
        self._gen = -1
        self._out: dict[int, socket.socket] = {}          # slot -> our connection to that node
        self._targets: tuple[tuple[int, socket.socket], ...] = ()
        self._in: dict[int, socket.socket] = {}           # fd -> connection accepted from a node
        self._ready: list[socket.socket] = []             # accepted connections epoll said are readable
        self._pending: deque[_Raw] = deque()               # frames of a packet recv() is returning one by one
        self._drained: deque[_Raw] = deque()               # drain()'s frames of one packet
        self._pending_sock: socket.socket | None = None   # holds the packet the pending frames came in
        self._last = [(-1, 0)] * SLOTS                     # per sender slot: (its id, last packet number)
        self._closed = False
        self.tx_dropped = 0      # packets a full connection refused (lost for that receiver only)
        self.rx_lost = 0         # packets this node missed, each gap reported by an error frame
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    # ------------------------------------------------------------------ send
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Put one frame on the bus. Never blocks (``timeout`` is accepted for the API and unused)."""
        self._check_fd(msg)
        self._send_packet(_encode(msg))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """Several frames in this order, one packet per 64: each receiver wakes once, reads them one by one.
        A CAN FD frame on a classic bus refuses the whole batch before any of it is sent."""
        for m in msgs:
            self._check_fd(m)
        self._send_packets([_encode(m) for m in msgs])

    def send_data_frames(self, frames: Sequence[tuple[int, bytes]]) -> None:
        """Standard-identifier classic data frames ``(COB-ID, payload of at most 8 bytes)`` in this order,
        packed as :meth:`send_batch` packs their messages, but no ``can.Message`` is built. Not checked, as
        ``can.Message(check=False)`` is not: the simulated drive's own frames."""
        self._send_packets([_pack(cob, 0, len(d), d) for cob, d in frames])

    def _send_packets(self, packed: list[bytes]) -> None:
        """Packed frames in order, one packet per 64."""
        for i in range(0, len(packed), _MAX_BATCH):
            self._send_packet(b"".join(packed[i:i + _MAX_BATCH]))

    def _check_fd(self, msg: can.Message) -> None:
        if msg.is_fd and not self._fd:
            raise can.CanOperationError(f"{self.channel_info}: opened with fd=False, cannot send a CAN FD frame")

    def _send_packet(self, frames: bytes) -> None:
        if self._closed:
            raise can.CanOperationError(f"{self.channel_info}: bus is shut down")
        with self._tx_lock:          # packet numbers in send order, one membership refresh at a time
            if self._registry.generation() != self._gen:
                self._refresh()
            self._seq = seq = (self._seq + 1) & 0xFFFFFFFF
            data = _HEAD.pack(_VERSION, self._slot, self._nonce, seq) + frames
            for slot, conn in self._targets:
                try:
                    conn.send(data, _SEND)
                except BlockingIOError:                 # that receiver is far behind: it loses this one
                    self.tx_dropped += 1
                except _GONE:                           # that node is gone
                    self._drop(slot)
                except OSError as exc:
                    raise can.CanOperationError(f"{self.channel_info}: send failed: {exc}") from exc

    def _refresh(self) -> None:
        """[on a membership change] Connect to nodes that joined, forget those that left."""
        gen, bits = self._registry.members()
        self._gen = gen
        want = {s for s in range(SLOTS) if bits >> s & 1 and (s != self._slot or self._echo)}
        for s in set(self._out) - want:
            self._out.pop(s).close()
        for s in want - set(self._out):
            conn = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET | socket.SOCK_CLOEXEC)
            conn.setblocking(False)
            try:
                conn.connect(self._registry.addresses[s])
            except BlockingIOError:                 # its backlog is full: try again at the next send
                conn.close()
                self._gen = -1
                continue
            except OSError:                          # it died without leaving
                conn.close()
                self._registry.reap(s)
                self._gen = -1
                continue
            self._out[s] = conn
        self._targets = tuple(sorted(self._out.items()))

    def _drop(self, slot: int) -> None:
        self._out.pop(slot).close()
        self._targets = tuple(sorted(self._out.items()))
        self._registry.reap(slot)
        self._gen = -1                              # reconnect if a new node took the slot

    # ------------------------------------------------------------------ receive
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._pending:
            return self._pop(), False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            while self._ready:
                # One packet per connection per epoll round: the next round lists it again if it
                # holds more, which is cheaper than a recv that fails (raises) on an empty one.
                conn = self._ready.pop()
                data = self._read(conn, _PEEK_NOW)
                if not data:
                    continue
                if self._parse(data, time.time(), self._pending):
                    self._pending_sock = conn
                    return self._pop(), False
                conn.recv(1, socket.MSG_DONTWAIT)  # not a localcan packet: discard
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            try:
                events = self._epoll.poll(-1 if wait is None else wait)
            except OSError as exc:
                raise can.CanOperationError(f"{self.channel_info}: receive failed: {exc}") from exc
            if self._note(events):                  # a new connection may hold frames already
                continue
            if not self._ready and deadline is not None and deadline - time.monotonic() <= 0:
                return None, False

    def _note(self, events: list[tuple[int, int]]) -> bool:
        """epoll's events: readable connections to ``_ready``, joining nodes accepted; -> a node joined."""
        lfd, joined = self._listener.fileno(), False
        for fd, _ in events:
            if fd == lfd:
                joined = self._accept()
            elif fd in self._in:
                self._ready.append(self._in[fd])
        return joined

    def _accept(self) -> bool:
        joined = False
        while True:
            try:
                conn, _ = self._listener.accept()
            except OSError:
                return joined
            joined = True
            conn.setblocking(False)
            self._in[conn.fileno()] = conn
            self._epoll.register(conn.fileno(), select.EPOLLIN)

    def _forget(self, conn: socket.socket) -> None:
        fd = conn.fileno()
        if self._in.pop(fd, None) is not None:
            self._epoll.unregister(fd)
        conn.close()

    def _pop(self) -> can.Message:
        return self._message(self._pop_raw())

    def _pop_raw(self) -> _Raw:
        raw = self._pending.popleft()
        if not self._pending:
            assert self._pending_sock is not None   # set with the frames it holds
            self._pending_sock.recv(1, socket.MSG_DONTWAIT)   # last frame of its packet: take it off
            self._pending_sock = None
        return raw

    def _message(self, raw: _Raw) -> can.Message:
        t, cob, flags, dlc, data, rx = raw
        return can.Message(timestamp=t, arbitration_id=cob, is_extended_id=bool(flags & _EXT),
                           is_remote_frame=bool(flags & _RTR), is_error_frame=bool(flags & _ERR),
                           is_fd=bool(flags & _FD), bitrate_switch=bool(flags & _BRS),
                           error_state_indicator=bool(flags & _ESI), dlc=dlc, data=data,
                           channel=self.channel, is_rx=rx)

    def _parse(self, data: bytes, t: float, out: deque[_Raw]) -> bool:
        """Append the packet's frames to ``out`` (after an error frame if packets were lost before it)."""
        if len(data) < _HEAD.size or data[0] != _VERSION:
            return False
        _, slot, nonce, seq = _HEAD.unpack_from(data)
        off, end, size = _HEAD.size, len(data), _FRAME.size
        last_nonce, last_seq = self._last[slot % SLOTS]
        self._last[slot % SLOTS] = (nonce, seq)
        n0 = len(out)
        if last_nonce == nonce and seq != (last_seq + 1) & 0xFFFFFFFF:
            self.rx_lost += (seq - last_seq - 1) & 0xFFFFFFFF
            out.append((t, _CAN_ERR_CRTL, _ERR, 8, bytes((0, _CAN_ERR_CRTL_RX_OVERFLOW, 0, 0, 0, 0, 0, 0)), True))
        rx = slot != self._slot
        while off + size <= end:
            cob, flags, dlc, n = _FRAME.unpack_from(data, off)
            off += size
            out.append((t, cob, flags, dlc, data[off:off + n], rx))
            off += n
        return len(out) > n0

    def drain(self, on_data: Callable[[int, bytes], object], on_other: Callable[[can.Message], object]) -> int:
        """[RT] Hand over every frame queued now, in arrival order, without waiting; -> how many.

        A received classic data frame with a standard identifier goes to ``on_data(cob, payload)``
        with no ``can.Message`` built (python-can's ``recv()`` builds one per frame: most of a
        frame's receive cost); any other frame (error, remote, extended, own echo) to
        ``on_other(msg)``, as ``recv()`` returns it. python-can's ``can_filters`` are not applied:
        a filtered bus is read with ``recv()`` (:func:`stoftsmc_drivers.buses.frame_drain`).
        """
        n = 0
        while self._pending:                    # the rest of a packet that recv() began
            n += 1
            self._hand(self._pop_raw(), on_data, on_other)
        out, ready = self._drained, self._ready
        while True:
            if not ready:
                try:
                    events = self._epoll.poll(0)
                except OSError as exc:
                    raise can.CanOperationError(f"{self.channel_info}: receive failed: {exc}") from exc
                if not events:
                    return n
                self._note(events)
                continue                        # a joining node's connection may already hold frames
            conn = ready.pop()
            data = self._read(conn, socket.MSG_DONTWAIT)
            if not data or not self._parse(data, time.time(), out):
                continue                        # nothing now, the node left, or not a localcan packet (dropped)
            while out:
                n += 1
                self._hand(out.popleft(), on_data, on_other)

    def _hand(self, raw: _Raw, on_data: Callable[[int, bytes], object],
              on_other: Callable[[can.Message], object]) -> None:
        if raw[2] & _NOT_DATA or not raw[5]:
            on_other(self._message(raw))
        else:
            on_data(raw[1], raw[4])

    def _read(self, conn: socket.socket, flags: int) -> bytes | None:
        """One packet of ``conn`` (``flags``: peek, or take it off); None: none now; b"": that node left
        or died (its connection is forgotten)."""
        try:
            data = conn.recv(_RECV_SIZE, flags)
        except BlockingIOError:
            return None
        except OSError:
            data = b""
        if not data:
            self._forget(conn)
        return data

    # ------------------------------------------------------------------ python-can API
    def fileno(self) -> int:
        """An epoll descriptor: readable while a frame, a packet or a joining node waits."""
        return self._epoll.fileno()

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
                for conn in [*self._out.values(), *self._in.values(), self._listener]:
                    conn.close()
                self._epoll.close()
                self._registry.close()
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> Sequence[can.typechecking.AutoDetectedConfig]:
        return [{"interface": "localcan", "channel": ch} for ch in live_channels()]
