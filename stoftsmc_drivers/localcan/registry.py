"""Who is on a ``localcan`` channel: 64 node slots named in the kernel, a shared membership word.

A node owns slot ``s`` of channel ``ch`` by binding its listening Unix socket to the abstract address
``\\0stoftsmc-localcan.<uid>.<ch>.<s>``. The kernel makes the claim atomic and frees the name
when the process exits, however it exits. A 24-byte file (``/dev/shm`` or the temp folder)
holds a seqlock generation and a 64-bit slot bitmap, so a sender learns of a joiner or a
leaver by reading one word of shared memory, without a system call. A bit left by a crashed
node is cleared by the first sender whose connection to it breaks, or taken over by the
next node that binds the free name. No process relays frames: nothing's death stops the bus.
"""

from __future__ import annotations

import errno
import fcntl
import mmap
import os
import re
import socket
import struct
import tempfile
from collections.abc import Callable

SLOTS = 64
_CHANNEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,31}\Z")
_FILE = struct.Struct("<8sQQ")          # magic, generation (odd while written), slot bitmap
_MAGIC = b"LCANREG1"
_GEN = struct.Struct("<Q")


def check_channel(channel: object) -> str:
    """The channel name, or ValueError saying what a name must look like."""
    if not isinstance(channel, str) or not _CHANNEL.match(channel):
        raise ValueError(f"localcan channel {channel!r}: expected 1-32 letters, digits, '_', '.' or '-' "
                         "starting with a letter or digit (e.g. can0)")
    return channel


def _folder() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


def registry_path(channel: str) -> str:
    return os.path.join(_folder(), f"stoftsmc-localcan.{os.getuid()}.{channel}")


def address(channel: str, slot: int) -> bytes:
    return f"\0stoftsmc-localcan.{os.getuid()}.{channel}.{slot}".encode()


def alive(addr: bytes) -> bool:
    """Whether a node listens at ``addr`` (a connection it will see open and close at once)."""
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    probe.setblocking(False)
    try:
        probe.connect(addr)
        return True
    except BlockingIOError:              # its backlog is full: alive, just not accepting yet
        return True
    except OSError:
        return False
    finally:
        probe.close()


def listening_all() -> dict[str, set[int]] | None:
    """{channel: slots with a listening socket} of this user, from /proc/net/unix (None if unreadable).

    Unlike :func:`alive` this opens no connection, so the live nodes see nothing.
    """
    prefix = f"@stoftsmc-localcan.{os.getuid()}."
    try:
        with open("/proc/net/unix") as f:
            lines = f.read().splitlines()[1:]
    except OSError:
        return None
    out: dict[str, set[int]] = {}
    for line in lines:
        parts = line.split()
        # Flags 00010000 (__SO_ACCEPTCON) marks a listening socket.
        if len(parts) >= 8 and parts[7].startswith(prefix) and parts[3] == "00010000":
            ch, _, slot = parts[7][len(prefix):].rpartition(".")
            if slot.isdigit():
                out.setdefault(ch, set()).add(int(slot))
    return out


def listening(channel: str) -> set[int] | None:
    """Slots of ``channel`` with a listening socket (see :func:`listening_all`)."""
    up = listening_all()
    return None if up is None else up.get(channel, set())


def sweep(keep: str) -> None:
    """Remove this user's registry files of channels (other than ``keep``) with no live node.

    The last node of a channel removes its file when it shuts down; this catches the files of
    channels whose last node was killed. Under each file's lock, so a node joining it meanwhile
    reopens a fresh one (see Registry._lock).
    """
    up = listening_all()
    if up is None:
        return
    prefix = f"stoftsmc-localcan.{os.getuid()}."
    folder = _folder()
    try:
        names = [n for n in os.listdir(folder) if n.startswith(prefix) and n[len(prefix):] != keep]
    except OSError:
        return
    for name in names:
        ch = name[len(prefix):]
        if up.get(ch):
            continue
        path = os.path.join(folder, name)
        try:
            fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            again = listening(ch)
            if os.fstat(fd).st_nlink and again is not None and not again:
                os.unlink(path)
        except OSError:
            pass
        finally:
            os.close(fd)


def _live(channel: str, bits: int) -> bool:
    """Whether any slot set in ``bits`` has a live node."""
    slots = [s for s in range(SLOTS) if bits >> s & 1]
    if not slots:
        return False
    up = listening(channel)
    if up is None:
        return any(alive(address(channel, s)) for s in slots)
    return bool(up.intersection(slots))


def live_channels() -> list[str]:
    """Channels of this user whose registry lists at least one slot (for can.detect_available_configs)."""
    prefix = f"stoftsmc-localcan.{os.getuid()}."
    out: list[str] = []
    try:
        names = os.listdir(_folder())
    except OSError:
        return out
    for name in sorted(names):
        if name.startswith(prefix):
            try:
                with open(os.path.join(_folder(), name), "rb") as f:
                    magic, _, bits = _FILE.unpack(f.read(_FILE.size))
            except (OSError, struct.error):
                continue
            ch = name[len(prefix):]
            if magic == _MAGIC and _live(ch, bits):
                out.append(ch)
    return out


class Registry:
    """One node's view of a channel's slot table; ``join`` binds a listening socket to a free slot.

    The last node to leave removes the file (under its lock); a node that opened it just
    before notices the removal once it holds the lock (no links left) and opens it afresh.
    """

    def __init__(self, channel: str):
        self.channel = check_channel(channel)
        self.path = registry_path(channel)
        self.addresses = tuple(address(channel, s) for s in range(SLOTS))
        self._fd, self._mm = self._open()

    def _open(self) -> tuple[int, mmap.mmap]:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                st = os.fstat(fd)
                if st.st_nlink == 0:                    # removed by a last leaver meanwhile
                    os.close(fd)
                    continue
                if st.st_uid != os.getuid():
                    raise PermissionError(f"localcan channel {self.channel!r}: {self.path} belongs to uid {st.st_uid}")
                if st.st_size < _FILE.size:
                    os.ftruncate(fd, _FILE.size)
                    os.pwrite(fd, _FILE.pack(_MAGIC, 0, 0), 0)
                mm = mmap.mmap(fd, _FILE.size)
                if mm[:8] != _MAGIC:
                    mm.close()
                    raise ValueError(f"localcan channel {self.channel!r}: {self.path} is not a localcan registry")
                fcntl.flock(fd, fcntl.LOCK_UN)
                return fd, mm
            except BaseException:
                os.close(fd)
                raise

    def _lock(self, wait: bool = True) -> None:
        """Hold the file's lock, on the file that is current (reopened if a last leaver removed ours).

        ``wait=False`` raises BlockingIOError instead of waiting for another holder.
        """
        while True:
            fcntl.flock(self._fd, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
            if os.fstat(self._fd).st_nlink:
                return
            self.close()
            self._fd, self._mm = self._open()

    def _unlock(self) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_UN)

    def generation(self) -> int:
        gen: int = _GEN.unpack_from(self._mm, 8)[0]
        return gen

    def members(self) -> tuple[int, int]:
        """(generation, bitmap), read consistently (seqlock: retry while a writer is at work)."""
        mm = self._mm
        while True:
            _, g1, bits = _FILE.unpack_from(mm, 0)
            if g1 & 1 == 0 and _GEN.unpack_from(mm, 8)[0] == g1:
                return g1, bits

    def join(self, sock: socket.socket, backlog: int) -> int:
        """Bind the listening ``sock`` to the lowest free slot, listen, list it; OSError when all are taken."""
        for slot in range(SLOTS):
            try:
                sock.bind(self.addresses[slot])
            except OSError as exc:
                if exc.errno == errno.EADDRINUSE:
                    continue
                raise
            sock.listen(backlog)
            self._lock()
            try:
                self._write(lambda bits: bits | (1 << slot))  # noqa: B023 - called within this iteration
            finally:
                self._unlock()
            sweep(keep=self.channel)
            return slot
        raise OSError(errno.EUSERS, f"localcan channel {self.channel!r}: all {SLOTS} node slots are in use")

    def leave(self, slot: int) -> None:
        """Unlist ``slot``; the last live node removes the file (slots of crashed nodes do not count)."""
        self._lock()
        try:
            bits = self._write(lambda bits: bits & ~(1 << slot))
            if not _live(self.channel, bits):
                os.unlink(self.path)
        finally:
            self._unlock()

    def reap(self, slot: int) -> None:
        """Clear ``slot`` if nothing listens at its name (its node died); a node that took it since keeps it.

        Called from send: never waits for the lock (a holder stopped mid-join must not stall a
        sender); when it is taken the slot stays listed and a later send reaps it.
        """
        try:
            self._lock(wait=False)
        except BlockingIOError:
            return
        try:
            if not alive(self.addresses[slot]):
                self._write(lambda bits: bits & ~(1 << slot))
        finally:
            self._unlock()

    def _write(self, change: Callable[[int], int]) -> int:
        gen: int
        bits: int
        _, gen, bits = _FILE.unpack_from(self._mm, 0)
        bits = change(bits) & (2**SLOTS - 1)
        _GEN.pack_into(self._mm, 8, gen + 1)             # odd: readers retry
        _GEN.pack_into(self._mm, 16, bits)
        _GEN.pack_into(self._mm, 8, gen + 2)
        return int(bits)

    def close(self) -> None:
        try:
            self._mm.close()
        finally:
            os.close(self._fd)
