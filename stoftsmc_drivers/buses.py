"""Open one python-can bus per configured channel (non-real-time, at start-up)."""

from __future__ import annotations

import contextlib
import socket
from collections.abc import Callable
from typing import Any

import can
from can.interfaces.socketcan import SocketcanBus  # Linux only, as the daemon is

from stoftsmc_base.errors import DriveError

from .bus_config import BusConfig
from .socketcan_drain import socketcan_drain

# Linux: without IP_MULTICAST_ALL = 0 a socket bound to INADDR_ANY:port receives every
# group *any* socket on the host joined on that port, so can0 would hear can1.
_IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)


def open_buses(bus: BusConfig) -> dict[str, can.BusABC]:
    """``{channel name: bus}``; a failure closes what was opened and raises DriveError naming the channel.

    udp_multicast buses receive their own frames (multicast loopback); callers
    drop the identifiers they send themselves. ``localcan`` (the built-in bus, module
    localcan.py) checks its channel name when opened.
    """
    out: dict[str, can.BusABC] = {}
    try:
        for ch in bus.channels:
            fd_aware = bus.interface in ("udp_multicast", "socketcan", "localcan")
            kwargs: dict[str, Any] = {"fd": ch.fd} if fd_aware else {}
            try:
                b = can.Bus(interface=bus.interface, channel=ch.channel, **kwargs)
            except (OSError, can.CanError, ValueError) as exc:
                raise DriveError(f"bus.channels.{ch.name}: cannot open {bus.interface} channel "
                                 f"{ch.channel!r}: {exc}") from exc
            out[ch.name] = b
            if bus.interface == "udp_multicast":
                sock = getattr(getattr(b, "_multicast", None), "_socket", None)
                if sock is not None and sock.family == socket.AF_INET:
                    sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
    except BaseException:
        close_buses(out)
        raise
    return out


class TxMessage(can.Message):
    """A standard-identifier data frame built without ``can.Message``'s keyword handling.

    The same slots and values as ``can.Message(arbitration_id=cob, data=data, is_extended_id=False)``
    in a third of its time: the simulated drive builds six of these per SYNC.
    """

    __slots__ = ()

    def __init__(self, cob: int, data: bytes) -> None:   # no super().__init__: its keyword handling is the cost
        self.timestamp = 0.0
        self.arbitration_id = cob
        self.is_extended_id = False
        self.is_remote_frame = False
        self.is_error_frame = False
        self.channel = None
        self.is_fd = False
        self.is_rx = True
        self.bitrate_switch = False
        self.error_state_indicator = False
        self.data = bytearray(data)
        self.dlc = len(data)


def send_frames(b: can.BusABC, msgs: list[can.Message]) -> None:
    """Send ``msgs`` in order; one datagram (one receiver wake-up) where the bus offers ``send_batch``."""
    batch = getattr(b, "send_batch", None)
    if batch is not None:
        batch(msgs)
    else:
        for m in msgs:
            b.send(m)


def send_data_frames(b: can.BusABC, frames: list[tuple[int, bytes]]) -> None:
    """Standard-identifier data frames ``(COB-ID, payload)`` in order: packed straight to the wire where
    the bus offers ``send_data_frames`` (the built-in bus), else sent as :class:`TxMessage` s."""
    raw = getattr(b, "send_data_frames", None)
    if raw is not None:
        raw(frames)
    else:
        send_frames(b, [TxMessage(cob, data) for cob, data in frames])


def frame_drain(b: can.BusABC, on_data: Callable[[int, bytes | bytearray], object],
                on_other: Callable[[can.Message], object]) -> Callable[[], int]:
    """A function that hands every frame queued on ``b`` now to ``on_data(cob, payload)`` (a classic or FD data
    frame with a standard identifier) or ``on_other(msg)`` (error, remote, extended), without waiting, and
    returns how many. With no ``can_filters`` on the bus: the built-in bus's ``drain``, or a SocketCAN bus's
    raw socket read directly (:mod:`.socketcan_drain`), neither building a ``can.Message`` per data frame;
    else python-can's ``recv(0)``, which applies the filters."""
    if getattr(b, "_filters", None) is None:
        fast = getattr(b, "drain", None)
        if fast is not None:
            return lambda: fast(on_data, on_other)
        if isinstance(b, SocketcanBus):
            return socketcan_drain(b.socket, b.channel, on_data, on_other)
    recv = b.recv

    def drain() -> int:
        n = 0
        while (m := recv(0.0)) is not None:
            n += 1
            if m.is_error_frame or m.is_extended_id or m.is_remote_frame:
                on_other(m)
            else:
                on_data(m.arbitration_id, m.data)
        return n

    return drain


def close_buses(buses: dict[str, can.BusABC]) -> None:
    for b in buses.values():
        # Shutting down: nothing useful is left to do with a failure.
        with contextlib.suppress(Exception):
            b.shutdown()
    buses.clear()


def fileno_or_none(b: can.BusABC) -> int | None:
    """The bus's selectable file descriptor, or None (python-can ``virtual`` has none)."""
    try:
        fd = b.fileno()
    except (NotImplementedError, AttributeError, OSError):
        return None
    return fd if isinstance(fd, int) and fd >= 0 else None
