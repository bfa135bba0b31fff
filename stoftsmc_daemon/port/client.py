"""An importable client of the command port (blocking, one request at a time, notifications queued).

Use::

    from stoftsmc_daemon.port.client import Client
    with Client("/run/stoftsmc/arm1.sock") as c:
        print(c.call("hello")["joints"])
        m = c.call("move_to", q=[0, -1.2, 1.0, 0, 0, 0])
        c.call("wait", motion_id=m["motion_id"], timeout_s=30)

Errors come back as :class:`RemoteError` (``code``, ``message``; codes in :mod:`.protocol`).
"""

from __future__ import annotations

import json
import socket
from collections import deque


class RemoteError(Exception):
    def __init__(self, code: int, message: str):
        super().__init__(f"{message} (code {code})")
        self.code, self.message = code, message


class Client:
    def __init__(self, path: str, timeout: float = 30.0):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        self.sock.connect(path)
        self._buf = b""
        self._id = 0
        self.notifications: deque[dict] = deque(maxlen=10000)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.sock.close()

    def send_line(self, line: bytes) -> None:
        self.sock.sendall(line)

    def read_message(self) -> dict:
        while b"\n" not in self._buf:
            data = self.sock.recv(1 << 16)
            if not data:
                raise ConnectionError("the daemon closed the connection")
            self._buf += data
        line, self._buf = self._buf.split(b"\n", 1)
        return json.loads(line)

    def call(self, method: str, **params):
        """Send one request, return its result (notifications that arrive meanwhile are queued)."""
        self._id += 1
        rid = self._id
        self.send_line(json.dumps({"jsonrpc": "2.0", "id": rid, "method": method, "params": params}).encode() + b"\n")
        while True:
            msg = self.read_message()
            if "id" not in msg:
                self.notifications.append(msg)
                continue
            if msg["id"] != rid:
                continue
            if "error" in msg:
                raise RemoteError(msg["error"]["code"], msg["error"]["message"])
            return msg["result"]

    def next_notification(self) -> dict:
        if self.notifications:
            return self.notifications.popleft()
        while True:
            msg = self.read_message()
            if "id" not in msg:
                return msg
