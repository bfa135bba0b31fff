"""[non-RT] The command port's server: one thread, non-blocking Unix stream sockets, bounded everything.

Bounds: :data:`MAX_CONNECTIONS` connections (more are accepted and closed at once), a line of
at most :data:`~.protocol.MAX_LINE` bytes (a longer one gets an error and the connection is
closed), :data:`MAX_BACKLOG` bytes of unsent replies per client (a subscriber that does not
read is dropped). A request never blocks the thread for longer than its planning: the motion's
hand-over (a tick or two), ``wait`` and ``reset_faults`` are answered later, polled. The loop never waits on this
thread: it reads the hand-over slot and nothing else.

The thread runs at ``realtime.helper_priority`` (SCHED_FIFO below the loop, off its CPU:
:mod:`stoftsmc_base.helper_sched`), so no normal process preempts it while it holds the GIL the loop
waits for. Its work is the clients', so it caps its own CPU share (:class:`~stoftsmc_base.duty.DutyCap`,
checked after each request and each pass of the event loop): a flood takes at most that share of a CPU
from the normal processes, and is served more slowly.

Socket: the listening fd systemd passes (``LISTEN_PID`` = this process, ``LISTEN_FDS`` ≥ 1,
fd 3), else a socket bound at the path (mode 0660; a stale socket file left by a dead
daemon is replaced, a live one is an error).
"""

from __future__ import annotations

import contextlib
import logging
import os
import selectors
import socket
import stat
import threading
import time
from collections.abc import Callable

from stoftsmc_base.duty import DutyCap
from stoftsmc_base.helper_sched import leave_realtime_to_loop
from stoftsmc_base.threads import leave_signals_to_main

from . import protocol as P
from .lease import Peer, peer_of
from .methods import Deferred, Methods

MAX_CONNECTIONS = 16
MAX_BACKLOG = 1 << 20          # bytes of replies and notifications not yet read by a client
MAX_SUBSCRIBE_HZ = 1000.0
SD_LISTEN_FDS_START = 3
log = logging.getLogger(__name__)


def listen_socket(path: str | None) -> tuple[socket.socket, str | None]:
    """(listening socket, path to unlink at the end or None): systemd's fd, else ``path`` bound here."""
    if os.environ.get("LISTEN_PID") == str(os.getpid()) and int(os.environ.get("LISTEN_FDS", "0") or 0) >= 1:
        sock = socket.socket(fileno=SD_LISTEN_FDS_START)
        for var in ("LISTEN_PID", "LISTEN_FDS", "LISTEN_FDNAMES"):
            os.environ.pop(var, None)
        if sock.family != socket.AF_UNIX or sock.type != socket.SOCK_STREAM:
            raise P.PortError(P.INTERNAL_ERROR, "LISTEN_FDS: fd 3 is not a Unix stream socket")
        sock.setblocking(False)
        return sock, None
    if not path:
        raise P.PortError(P.INTERNAL_ERROR, "no control socket path and no socket from systemd")
    if os.path.exists(path):
        if not stat.S_ISSOCK(os.stat(path).st_mode):
            raise OSError(f"{path}: exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(path)
            raise OSError(f"{path}: another process is listening there")
        except (ConnectionRefusedError, FileNotFoundError):
            os.unlink(path)       # a dead daemon's socket file
        finally:
            probe.close()
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(path)
    os.chmod(path, 0o660)
    sock.listen(64)
    sock.setblocking(False)
    return sock, path


class _Conn:
    def __init__(self, sock: socket.socket, peer: Peer):
        self.sock, self.peer = sock, peer
        self.rbuf = bytearray()
        self.wbuf = bytearray()
        self.sub_period: float | None = None
        self.sub_next = 0.0
        self.deferred: list[tuple[object, str, dict, Deferred]] = []
        self.closed = False


class Server:
    """Serve ``methods`` on ``listener`` in a thread. ``log_command(peer, method, params, outcome)``
    records every command (not ``state``); it runs in this thread."""

    def __init__(self, listener: socket.socket, methods: Methods, log_command: Callable[..., None],
                 unlink: str | None = None, duty: DutyCap | None = None):
        self.listener, self.methods, self.log_command, self.unlink = listener, methods, log_command, unlink
        self._halt = threading.Event()                     # close(): ends a throttled sleep at once
        self.duty = DutyCap(sleep=self._halt.wait) if duty is None else duty   # this thread's CPU share
        self.sel = selectors.DefaultSelector()
        self.conns: dict[int, _Conn] = {}
        self._ids = 0
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self.thread = threading.Thread(target=self._run, name="stoftsmc-port", daemon=True)
        self.counts = {"accepted": 0, "refused_full": 0, "dropped_slow": 0, "closed_long_line": 0, "requests": 0}

    def start(self) -> Server:
        self.sel.register(self.listener, selectors.EVENT_READ, None)
        self.sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self.thread.start()
        return self

    def close(self) -> None:
        self._stop = True
        self._halt.set()
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        self.thread.join(5.0)
        for c in list(self.conns.values()):
            self._close(c, leave=False)
        self.sel.close()
        self.listener.close()
        self._wake_r.close()
        self._wake_w.close()
        if self.unlink:
            with contextlib.suppress(OSError):
                os.unlink(self.unlink)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        leave_signals_to_main()
        leave_realtime_to_loop()
        while not self._stop:
            now = time.monotonic()
            timeout = 0.05
            for c in self.conns.values():
                if c.sub_period is not None:
                    timeout = min(timeout, max(0.0, c.sub_next - now))
                for d in c.deferred:
                    timeout = min(timeout, d[3].poll_s)
            try:
                events = self.sel.select(timeout if timeout >= 0.001 else 0)
            except OSError:
                continue
            if not events and 0 < timeout < 0.001:
                time.sleep(timeout)         # epoll's timeout is in whole ms: a hand-over is polled finer
            for key, mask in events:
                if key.data == "wake":
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                elif key.data is None:
                    self._accept()
                else:
                    c = key.data
                    if mask & selectors.EVENT_READ and not c.closed:
                        self._read(c)
                    if mask & selectors.EVENT_WRITE and not c.closed:
                        self._flush(c)
            self._timers()
            self.duty.check()

    def _accept(self) -> None:
        for _ in range(64):
            try:
                sock, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if len(self.conns) >= MAX_CONNECTIONS:
                self.counts["refused_full"] += 1
                try:
                    sock.setblocking(False)
                    sock.send(P.error(None, P.BUSY, f"too many connections (at most {MAX_CONNECTIONS})"))
                except OSError:
                    pass
                sock.close()
                continue
            sock.setblocking(False)
            self._ids += 1
            try:
                peer = peer_of(sock, self._ids)
            except OSError:
                sock.close()
                continue
            c = _Conn(sock, peer)
            self.conns[self._ids] = c
            self.sel.register(sock, selectors.EVENT_READ, c)
            self.counts["accepted"] += 1

    def _read(self, c: _Conn) -> None:
        try:
            data = c.sock.recv(P.MAX_LINE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._close(c)
            return
        c.rbuf += data
        while not c.closed:
            i = c.rbuf.find(b"\n")
            if (i < 0 and len(c.rbuf) > P.MAX_LINE) or i + 1 > P.MAX_LINE:
                self.counts["closed_long_line"] += 1
                self._send(c, P.error(None, P.INVALID_REQUEST, f"line longer than {P.MAX_LINE} bytes: "
                                                               "connection closed"))
                self._flush(c)
                self._close(c)
                return
            if i < 0:
                return
            line = bytes(c.rbuf[:i])
            del c.rbuf[:i + 1]
            if line.strip():
                self._handle(c, line)

    def _handle(self, c: _Conn, line: bytes) -> None:
        self.counts["requests"] += 1
        self.duty.check()          # one read may hold many requests: the cap between them
        rid: object = None
        method, params = "?", {}
        try:
            rid, method, params = P.parse_request(line)
            if method == "subscribe":
                P.only(params, ("rate_hz",), "subscribe")
                hz = P.number(params, "rate_hz", lo=0.1, hi=MAX_SUBSCRIBE_HZ, default=10.0)
                c.sub_period, c.sub_next = 1.0 / hz, time.monotonic()
                result: object = {"rate_hz": hz}
            elif method == "unsubscribe":
                P.only(params, (), "unsubscribe")
                result = {"subscribed": c.sub_period is not None}
                c.sub_period = None
            else:
                fn = self.methods.table.get(method)
                if fn is None:
                    raise P.PortError(P.METHOD_NOT_FOUND, f"unknown method {method!r}"[:200])
                result = fn(c.peer, params)
            if isinstance(result, Deferred):
                c.deferred.append((rid, method, params, result))
                return
            self._answer(c, rid, method, params, result=result)
        except P.PortError as exc:
            if rid is None and exc.code in (P.PARSE_ERROR, P.INVALID_REQUEST):
                rid = P.request_id(line)
            self._answer(c, rid, method, params, error=exc, always=exc.code in (P.PARSE_ERROR, P.INVALID_REQUEST))
        except Exception as exc:     # a defect here must not end the port: one line to the client and the log
            log.warning("stoftsmc run: command port: %s failed: %s: %s", method, type(exc).__name__, exc)
            self._answer(c, rid, method, params, error=P.PortError(P.INTERNAL_ERROR, f"{type(exc).__name__}: {exc}"))

    def _answer(self, c: _Conn, rid, method: str, params: dict, *, result=None, error: P.PortError | None = None,
                always: bool = False) -> None:
        if method != "state":
            self.log_command(c.peer, method, params, result, error)
        if rid is None and not always:
            return          # a notification gets no reply
        self._send(c, P.error(rid, error.code, error.message) if error is not None else P.reply(rid, result))

    def _timers(self) -> None:
        now = time.monotonic()
        for c in list(self.conns.values()):
            if c.closed:
                continue
            if c.sub_period is not None and now >= c.sub_next:
                c.sub_next = max(c.sub_next + c.sub_period, now)
                self._send(c, P.notification("state", self.methods.state_now()))
            for item in list(c.deferred):
                rid, method, params, d = item
                try:
                    res = d.poll()
                except P.PortError as exc:
                    c.deferred.remove(item)
                    self._answer(c, rid, method, params, error=exc)
                    continue
                if res is not None:
                    c.deferred.remove(item)
                    self._answer(c, rid, method, params, result=res)

    def _send(self, c: _Conn, data: bytes) -> None:
        if c.closed:
            return
        if len(c.wbuf) + len(data) > MAX_BACKLOG:
            self.counts["dropped_slow"] += 1
            self._close(c)            # a client that does not read is dropped, never waited for
            return
        c.wbuf += data
        self._flush(c)

    def _flush(self, c: _Conn) -> None:
        while c.wbuf and not c.closed:
            try:
                sent = c.sock.send(c.wbuf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self._close(c)
                return
            del c.wbuf[:sent]
        if c.closed:
            return
        with contextlib.suppress(KeyError, ValueError, OSError):
            self.sel.modify(c.sock, selectors.EVENT_READ | (selectors.EVENT_WRITE if c.wbuf else 0), c)

    def _close(self, c: _Conn, leave: bool = True) -> None:
        if c.closed:
            return
        c.closed = True
        self.conns.pop(c.peer.conn_id, None)
        with contextlib.suppress(KeyError, ValueError):
            self.sel.unregister(c.sock)
        c.sock.close()
        if leave:
            what = self.methods.on_leave(c.peer)
            if what is not None:
                self.log_command(c.peer, "disconnect", {}, {"lease": "released", "then": what}, None)
