"""Who may move the arm: operators by SO_PEERCRED, and the one motion lease.

A client takes the lease with its first motion command and keeps it until ``release`` or
until it disconnects; another operator's motion command gets "busy" meanwhile.
"""

from __future__ import annotations

import errno
import socket
import struct
from dataclasses import dataclass, field

from .protocol import BUSY, NOT_PERMITTED, PortError


@dataclass
class Peer:
    conn_id: int
    pid: int
    uid: int
    gid: int
    groups: frozenset[int] = field(default_factory=frozenset)


SO_PEERGROUPS = getattr(socket, "SO_PEERGROUPS", 59)   # Linux >= 4.13; Python's socket module lacks the name
MAX_GROUPS = 65536                                    # NGROUPS_MAX


def peer_of(sock: socket.socket, conn_id: int) -> Peer:
    """SO_PEERCRED's pid, uid, gid and SO_PEERGROUPS' supplementary groups, all as of the peer's connect.

    The groups come from the socket, not from /proc/PID/status: under the shipped unit's
    ``ProtectProc=invisible`` the daemon cannot see another user's processes in /proc.
    """
    pid, uid, gid = struct.unpack("3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i")))
    groups: frozenset[int] = frozenset()
    for size in (64, MAX_GROUPS):
        try:
            raw = sock.getsockopt(socket.SOL_SOCKET, SO_PEERGROUPS, 4 * size)
        except OSError as exc:
            if exc.errno == errno.ERANGE:       # more than `size` groups: ask again with room for all
                continue
            break                               # a kernel without SO_PEERGROUPS: uid and gid only
        groups = frozenset(struct.unpack(f"{len(raw) // 4}I", raw[:len(raw) // 4 * 4]))
        break
    return Peer(conn_id, pid, uid, gid, groups)


class Lease:
    def __init__(self, uids: frozenset[int], gids: frozenset[int]):
        self.uids, self.gids = uids, gids
        self.holder: int | None = None      # conn_id

    def is_operator(self, p: Peer) -> bool:
        return p.uid in self.uids or p.gid in self.gids or bool(p.groups & self.gids)

    def require_operator(self, p: Peer, method: str) -> None:
        if not self.is_operator(p):
            raise PortError(NOT_PERMITTED, f"{method}: uid {p.uid} (gid {p.gid}) is not an operator "
                            "(control.operators)")

    def check(self, p: Peer, method: str) -> None:
        """May ``p`` send a motion command now (an operator, the lease free or its own)?"""
        self.require_operator(p, method)
        if self.holder is not None and self.holder != p.conn_id:
            raise PortError(BUSY, f"{method}: another client (connection {self.holder}) holds the motion lease")

    def take(self, p: Peer) -> None:
        """After ``check``, once the motion started: the lease is ``p``'s until release or it leaves."""
        self.holder = p.conn_id

    def release(self, p: Peer) -> bool:
        if self.holder == p.conn_id:
            self.holder = None
            return True
        return False
