"""The command port by socket activation, on the host: ``systemd-socket-activate`` plays systemd.

It listens, and on the first connection execs the program with the socket as fd 3,
``LISTEN_PID`` = that process and ``LISTEN_FDS=1``, as a ``.socket`` unit with ``Accept=no``
does. Also: an operator by a supplementary group is known from the socket (SO_PEERGROUPS),
not from /proc, which the shipped unit's ``ProtectProc=invisible`` hides. The systemd guest
(tests/systemd) runs the same with real units, two instances and a non-operator.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time

import pytest

from stoftsmc_daemon.port.client import Client
from stoftsmc_daemon.port.lease import peer_of
from tests.helpers.daemon_run import REPO, START_TIMEOUT, Sim, _cli, _env, daemon_config


def _activator() -> str:
    tool = shutil.which("systemd-socket-activate")
    if tool is None:
        pytest.fail("systemd-socket-activate not found: install Debian's `systemd` package", pytrace=False)
    return tool


def _wait_for(path, proc, timeout=30.0) -> None:
    end = time.monotonic() + timeout
    while not os.path.exists(path):
        assert proc.poll() is None and time.monotonic() < end, proc.communicate()
        time.sleep(0.02)


ADOPT = """
import os
from stoftsmc_daemon.port.server import listen_socket
pid = os.environ.get("LISTEN_PID")
sock, unlink = listen_socket(None)
print(pid == str(os.getpid()), sock.fileno(), sock.getsockname(), unlink,
      [v for v in ("LISTEN_PID", "LISTEN_FDS", "LISTEN_FDNAMES") if v in os.environ])
"""


def test_listen_socket_adopts_the_inherited_fd(tmp_path):
    path = str(tmp_path / "a.sock")
    proc = subprocess.Popen([_activator(), "-l", path, sys.executable, "-c", ADOPT], cwd=REPO, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(path, proc)
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
        c.connect(path)                       # the first connection execs the program
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    # fd 3 at the path systemd bound, nothing to unlink (systemd's file), the variables consumed
    assert out.split() == ["True", "3", path, "None", "[]"], out


def test_supplementary_groups_come_from_the_socket_not_proc(tmp_path, monkeypatch):
    """A client in groups 4242 and 4343: its peer record has them even with /proc unreadable."""
    if os.geteuid() != 0:
        pytest.fail("needs root (the client process sets its own supplementary groups)", pytrace=False)
    path = str(tmp_path / "g.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(path)
    srv.listen(1)
    client = subprocess.Popen(
        [sys.executable, "-c", f"import socket, time; s = socket.socket(socket.AF_UNIX); s.connect({path!r}); "
                               "time.sleep(30)"], preexec_fn=lambda: os.setgroups([4242, 4343]))
    try:
        conn, _ = srv.accept()
        real_open = open

        def no_proc(file, *a, **k):
            if str(file).startswith("/proc/"):
                raise PermissionError(13, "hidden (ProtectProc=invisible)", file)
            return real_open(file, *a, **k)
        monkeypatch.setattr("builtins.open", no_proc)
        peer = peer_of(conn, 7)
        monkeypatch.undo()
        assert (peer.pid, peer.uid, peer.groups) == (client.pid, 0, frozenset({4242, 4343}))
        conn.close()
    finally:
        client.kill()
        client.wait()
        srv.close()


@pytest.mark.slow
def test_a_connection_starts_the_daemon_and_it_serves_the_socket(tmp_path):
    cfg = daemon_config(tmp_path)
    path = str(tmp_path / "arm.sock")
    sim = Sim(cfg)
    # no --control and no control.socket: the daemon's port is the fd it inherits
    proc = subprocess.Popen([_activator(), "-l", path, *_cli("run", "--config", cfg, "--log-dir", tmp_path / "logs")],
                            cwd=REPO, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(path, proc)
        assert proc.poll() is None
        # The requests wait in the socket while the daemon starts up; answered once it holds.
        with Client(path, timeout=START_TIMEOUT) as c:
            hello = c.call("hello")
            assert hello["protocol"] == 1 and len(hello["joints"]) == 6 and hello["operator"] is True
            st = c.call("state")
            while st["tick"] < 0:                 # served from just before the first tick: -1 until it ends
                time.sleep(0.01)
                st = c.call("state")
            assert st["mode"] == "HOLDING" and st["fault"] is None and len(st["q"]) == 6, st
            with Client(path) as other:           # the listening socket goes on accepting
                assert other.call("state")["tick"] >= st["tick"]
            assert c.call("shutdown") == {"stopping": True}
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        sim.stop()
    assert proc.returncode == 0, err[-3000:]
    assert "state: STOPPED" in out + err, (out + err)[-3000:]
    assert os.path.exists(path)      # systemd's socket file: the daemon did not unlink it
