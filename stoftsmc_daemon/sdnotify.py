"""systemd's sd_notify protocol without libsystemd: datagrams to ``$NOTIFY_SOCKET``.

``READY=1`` once the drives are enabled and the loop runs (Type=notify),
``WATCHDOG=1`` at least every ``WATCHDOG_USEC / 2`` (WatchdogSec=),
``STOPPING=1`` when the loop has ended (with ``WATCHDOG_USEC=`` raised for the shut-down).
A leading ``@`` in the socket path means
Linux's abstract namespace (a NUL byte). Outside systemd (no ``NOTIFY_SOCKET``)
every call is a no-op, so the same daemon runs from a shell.
"""

from __future__ import annotations

import os
import socket

SHUTDOWN_WATCHDOG_S = 30.0    # the watchdog's timeout from STOPPING=1 on (systemd >= 236 takes WATCHDOG_USEC=)


class Notifier:
    """One unbound datagram socket to the service manager; sends never block or raise."""

    def __init__(self, environ: dict | None = None):
        env = os.environ if environ is None else environ
        path = env.get("NOTIFY_SOCKET") or ""
        self.address: str | bytes | None = None
        self.sock: socket.socket | None = None
        if path.startswith("@"):
            self.address = "\0" + path[1:]
        elif path.startswith("/"):
            self.address = path
        if self.address is not None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self.sock.setblocking(False)
        self.watchdog_ns = 0   # 0 = no watchdog requested
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_ns = int(usec) * 1000
            except ValueError:
                self.watchdog_ns = 0
        self._next_wd_ns = 0
        self._wd_msg = b"WATCHDOG=1"

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def send(self, message: str | bytes) -> bool:
        """[RT-safe] One datagram (``KEY=value`` lines); False when not under systemd or the send failed."""
        if self.sock is None:
            return False
        data = message.encode() if isinstance(message, str) else message
        try:
            self.sock.sendto(data, self.address)
            return True
        except OSError:
            return False

    def ready(self, status: str = "") -> bool:
        return self.send("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def stopping(self, status: str = "") -> bool:
        """The loop has ended: ``STOPPING=1``, and with a watchdog one last pet and its timeout raised to
        :data:`SHUTDOWN_WATCHDOG_S`. Nothing pets it while the drives are disabled, the log is closed
        and the interpreter exits: at WatchdogSec=5s a loaded guest's controlled stop, report printed,
        was killed as a watchdog failure (seen); a hung shut-down is still killed, later."""
        msg = "STOPPING=1"
        if self.watchdog_ns:
            msg += f"\nWATCHDOG=1\nWATCHDOG_USEC={max(self.watchdog_ns // 1000, int(SHUTDOWN_WATCHDOG_S * 1e6))}"
        return self.send(msg + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> bool:
        return self.send(f"STATUS={status}")

    def watchdog(self, now_ns: int) -> None:
        """[RT] Pet the watchdog when due (every WATCHDOG_USEC / 4); call every tick with monotonic ns."""
        if self.watchdog_ns and now_ns >= self._next_wd_ns:
            self._next_wd_ns = now_ns + self.watchdog_ns // 4   # /4: margin under the /2 systemd asks for
            self.send(self._wd_msg)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
