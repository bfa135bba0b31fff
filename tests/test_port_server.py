"""The command port's server in process: a real Unix socket, the methods, a thread playing the loop.

No drives: the loop is a thread sampling the LiveReference every ms and filling a record, as
the daemon does. Covers who may move (operators by SO_PEERCRED), the lease, bounds (connections,
line length, a subscriber that never reads) and the error replies.
"""

from __future__ import annotations

import contextlib
import os
import socket
import threading
import time

import numpy as np
import pytest

from stoftsmc_daemon.log.schema import record_view_dtype, ring_dtype
from stoftsmc_daemon.port.client import Client, RemoteError
from stoftsmc_daemon.port.handover import GainHandOver, LiveReference
from stoftsmc_daemon.port.lease import Lease
from stoftsmc_daemon.port.methods import Methods
from stoftsmc_daemon.port.planner import Planner
from stoftsmc_daemon.port.protocol import BUSY, INVALID_PARAMS, MAX_LINE, NOT_PERMITTED, REFUSED_IN_STATE
from stoftsmc_daemon.port.server import MAX_CONNECTIONS, Server, listen_socket
from stoftsmc_daemon.port.view import LoopView
from stoftsmc_daemon.reference.kinds import Hold
from stoftsmc_daemon.safety import Cause, State
from tests.helpers.realtime_main import helper_threads_under_a_realtime_main

N, H = 6, 0.001


class _Safety:
    state, cause, reason = State.RUN, Cause.NONE, ""


class Loop:
    def __init__(self, ref, view, record, gains):
        self.ref, self.view, self.rec, self.gains = ref, view, record, gains
        self.stop = False
        self.q, self.v, self.a = np.zeros(N), np.zeros(N), np.zeros(N)
        self.max_da = 0.0
        self.paused = False        # True: no tick sampled (the hand-over stays unanswered), as a late loop
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        t0, k, a_prev = time.monotonic(), 0, np.zeros(N)
        while not self.stop:
            if self.paused:
                time.sleep(H)
                t0, k = time.monotonic() - k * H, k     # on resume, tick k is due at once
                continue
            self.view.begin = k
            self.gains.take(k, self.view.safety.state == State.RUN)   # as ControlTick does at its start
            self.ref.sample(k * H, self.q, self.v, self.a)
            self.max_da = max(self.max_da, float(np.abs(self.a - a_prev).max()))
            a_prev[:] = self.a
            r = self.rec
            r["tick"], r["t"], r["q"], r["q_ref"], r["v_ref"], r["a_ref"] = k, k * H, self.q, self.q, self.v, self.a
            self.view.end = k
            k += 1
            time.sleep(max(0.0, t0 + k * H - time.monotonic()))


class _Switch:
    """A prepared gain switch as the fixture's loop sees it: apply() is counted."""

    def __init__(self, old, new):
        self.previous, self.name, self.changes, self.applied = old, new, ["g"], 0

    def apply(self):
        self.applied += 1


@pytest.fixture
def port(tmp_path):
    def make(uids=None, on_disconnect="hold", duty=None):
        uids = {os.geteuid()} if uids is None else uids
        rec = np.zeros(1, record_view_dtype(ring_dtype(0)))
        events = []
        view = LoopView(rec, _Safety(), "sto-ftsmc", "tuned", lambda *a, **k: events.append((a, k)))
        ref = LiveReference(Hold(np.zeros(N)), H)
        pl = Planner(-np.pi * np.ones(N), np.pi * np.ones(N), np.ones(N), 4 * np.ones(N), 40 * np.ones(N),
                     [f"j{i + 1}" for i in range(N)], H)
        lease = Lease(frozenset(uids), frozenset())
        gains, switches = GainHandOver(), []

        def switch(old, new):
            switches.append(_Switch(old, new))
            return switches[-1]
        methods = Methods(view, ref, pl, lease, stream_timeout_s=0.1, on_disconnect=on_disconnect,
                          gain_sets=["tuned", "soft"], gains=gains, switch=switch)
        path = str(tmp_path / "p.sock")
        listener, unlink = listen_socket(path)
        logged = []
        srv = Server(listener, methods, lambda *a: logged.append(a), unlink=unlink, duty=duty).start()
        loop = Loop(ref, view, rec, gains)
        loop.switches, loop.events = switches, events
        made.append((srv, loop))
        while ref.k < 5:
            time.sleep(0.001)
        return path, srv, loop, logged, view
    made: list = []
    yield make
    for srv, loop in made:
        loop.stop = True
        loop.thread.join()
        srv.close()


def test_a_non_operator_reads_but_may_not_move(port):
    path, _srv, loop, logged, _ = port(uids={os.geteuid() + 12345})
    with Client(path) as c:
        assert c.call("hello")["operator"] is False
        assert c.call("state")["mode"] == "HOLDING"
        for method, params in (("move_to", {"q": [0.1] * N}), ("hold", {}), ("shutdown", {}),
                               ("stream", {"q": [0.0] * N}), ("reset_faults", {}), ("set_gains", {"name": "soft"})):
            with pytest.raises(RemoteError) as err:
                c.call(method, **params)
            assert err.value.code == NOT_PERMITTED
            assert f"uid {os.geteuid()}" in err.value.message and "not an operator" in err.value.message
    assert loop.ref.active is None          # nothing moved
    assert {a[1] for a in logged} >= {"move_to", "hold", "shutdown"}
    assert all(a[4] is not None for a in logged if a[1] == "move_to")


def _request(c: Client, rid: int, method: str, **params) -> None:
    import json

    c.send_line(json.dumps({"jsonrpc": "2.0", "id": rid, "method": method, "params": params}).encode() + b"\n")


def _pending(c: Client) -> bool:
    """Bytes from the server wait unread on ``c`` (select: a socket with a timeout waits in recv)."""
    import select

    return bool(select.select([c.sock], [], [], 0)[0])


def test_a_motion_being_handed_over_does_not_hold_up_the_other_clients(port):
    """The loop adopts a motion a tick or two after the post; the port serves the others meanwhile (the
    port's thread waited in the hand-over: a state request queued behind every stream setpoint, 1.7 ms
    median, 8.9 ms p99 under load, which was the state round trip's p99). Two motions sent back to back
    are handed over one after the other, the second from the first's commanded state."""
    path, _srv, loop, _, _ = port()
    a, b = Client(path), Client(path)
    loop.paused = True
    _request(a, 1, "move_to", q=[0.3] * N)
    _request(a, 2, "stream", q=[0.1] * N)
    time.sleep(0.02)
    assert b.call("state")["mode"] == "HOLDING"       # answered while a's motion waits for the loop
    assert loop.ref.slot.item is not None and loop.ref.active is None
    assert not _pending(a)                            # and a has no reply yet
    loop.paused = False
    first, second = a.read_message(), a.read_message()
    assert [first["id"], second["id"]] == [1, 2], (first, second)
    assert second["result"]["k_start"] > first["result"]["k_start"]
    assert loop.ref.active.motion_id == second["result"]["motion_id"] and loop.ref.active.kind == "stream"
    time.sleep(0.05)
    assert loop.max_da <= 40 * H * (1 + 1e-6)           # no step in acceleration beyond one tick of jerk
    a.close()
    b.close()


def test_lease_busy_release_and_disconnect_holds(port):
    path, _srv, loop, logged, _ = port()
    a, b = Client(path), Client(path)
    m = a.call("move_to", q=[0.5] * N, limits={"velocity": 0.2})
    with pytest.raises(RemoteError) as err:
        b.call("move_to", q=[0.0] * N)
    assert err.value.code == BUSY
    time.sleep(0.3)
    a.close()
    t_end = time.monotonic() + 5
    while (loop.ref.active is None or loop.ref.active.kind != "hold") and time.monotonic() < t_end:
        time.sleep(0.01)
    assert loop.ref.active.kind == "hold" and loop.ref.active.motion_id > m["motion_id"]
    assert any(x[1] == "disconnect" for x in logged)
    h = b.call("hold")                      # the lease is free again
    w = b.call("wait", motion_id=h["motion_id"], timeout_s=5)
    assert w["status"] == "done" and abs(loop.q[0]) < 0.2 and np.abs(loop.v).max() == 0.0
    assert b.call("release") == {"released": True}
    b.close()
    assert loop.max_da <= 40 * H * (1 + 1e-6)


def test_set_gains_only_while_holding_switched_at_a_tick_boundary(port):
    path, _srv, loop, logged, view = port()
    with Client(path) as c:
        with pytest.raises(RemoteError) as err:
            c.call("set_gains", name="nope")
        assert (err.value.code, err.value.message) == (INVALID_PARAMS, "name: no gain set 'nope' (have tuned, soft)")
        k_asked = loop.ref.k
        r = c.call("set_gains", name="soft")
        assert r == {"gains": "soft", "previous": "tuned", "k_start": loop.gains.taken_tick, "changed": ["g"]}
        assert r["k_start"] >= k_asked and [(x.previous, x.name, x.applied) for x in loop.switches] == [
            ("tuned", "soft", 1)]
        assert c.call("state")["gains"] == "soft"
        ev = [a for a, _k in loop.events if a[1] == "gains"]
        assert ev == [("info", "gains", f"gains soft from tick {r['k_start']} (were tuned)", r["k_start"])]
        assert loop.events[-1][1]["data"] == {"gains": "soft", "previous": "tuned", "tick": r["k_start"]}
        m = c.call("move_to", q=[0.2] * N)
        with pytest.raises(RemoteError) as err:
            c.call("set_gains", name="tuned")
        assert err.value.code == REFUSED_IN_STATE
        assert err.value.message.startswith(f"set_gains: only while holding (mode MOVING: move_to motion "
                                            f"{m['motion_id']} until tick ")
        assert c.call("wait", motion_id=m["motion_id"], timeout_s=10)["status"] == "done"
        assert c.call("set_gains", name="tuned")["previous"] == "soft"      # holding again
        for stop, state, seen in ((("test stop"), State.RUN, "STOPPING"), (None, State.FAULT, "FAULT")):
            view.stop_request, view.safety.state = stop, state
            with pytest.raises(RemoteError) as err:
                c.call("set_gains", name="soft")
            assert (err.value.code, err.value.message) == (REFUSED_IN_STATE,
                                                           f"set_gains: only while holding (state {seen})")
    assert len(loop.switches) == 2 and view.gains == "tuned"
    assert [a[1] for a in logged if a[1] == "set_gains"] == ["set_gains"] * 6     # every request logged


def test_motion_refused_when_not_running(port):
    path, _srv, _loop, _logged, view = port()
    view.stop_request = "test"
    with Client(path) as c, pytest.raises(RemoteError) as err:
        c.call("move_to", q=[0.1] * N)
    assert err.value.code == REFUSED_IN_STATE


def test_bounds_connections_long_lines_and_a_subscriber_that_never_reads(port):
    path, srv, _loop, _logged, _ = port()
    held = [Client(path) for _ in range(MAX_CONNECTIONS)]
    extra = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    extra.connect(path)
    extra.settimeout(5)
    assert b"too many connections" in extra.recv(4096)
    extra.close()
    for c in held:
        c.close()
    time.sleep(0.2)
    # a line over the bound: one error, then the connection is closed
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(path)
    s.settimeout(5)
    with contextlib.suppress(OSError):
        s.sendall(b"x" * (MAX_LINE + 10))
    got = b""
    while True:
        try:
            d = s.recv(4096)
        except OSError:
            break
        if not d:
            break
        got += d
    assert b"longer than 65536 bytes" in got
    s.close()
    # a subscriber that never reads is dropped once its backlog is full
    lazy = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    lazy.connect(path)
    lazy.sendall(b'{"jsonrpc":"2.0","id":1,"method":"subscribe","params":{"rate_hz":1000}}\n')
    t_end = time.monotonic() + 30
    while srv.counts["dropped_slow"] == 0 and time.monotonic() < t_end:
        time.sleep(0.05)
    assert srv.counts["dropped_slow"] == 1
    lazy.close()
    with Client(path) as c:                  # the port still serves
        assert c.call("state")["tick"] > 0


def test_a_flood_of_requests_makes_the_port_thread_sleep_past_its_cpu_budget(port):
    """The duty cap on the port thread's own CPU clock, the wall clock held still (every request falls
    in one window) and the sleep recorded: 0.1 ms of CPU a window, and 300 requests in one go cost more.
    Every request is still answered; the thread was made to sleep between them, and in its own thread."""
    import json

    from stoftsmc_base.duty import DutyCap

    slept = []
    cap = DutyCap(0.0001, 1_000_000_000, clock=lambda: 0, sleep=lambda s: slept.append(threading.get_ident()))
    path, srv, *_ = port(duty=cap)
    with Client(path) as c:
        c.sock.sendall(b"".join(json.dumps({"jsonrpc": "2.0", "id": i, "method": "state"}).encode() + b"\n"
                                for i in range(300)))
        ids = [c.read_message()["id"] for _ in range(300)]
    assert ids == list(range(300))
    assert cap.throttled >= 1 and set(slept) == {srv.thread.ident}


def test_a_throttled_port_thread_does_not_hold_the_stop(port):
    """The port thread asleep past its CPU budget (its CPU clock made to gain a minute at every reading,
    so the cap's sleep is minutes long) ends as soon as the daemon closes the port: close() joins it for
    at most 5 s, and the thread must be gone by then, not left asleep."""
    import itertools

    _, srv, *_ = port()
    real, minutes = srv.duty.cpu, itertools.count()
    srv.duty.cpu = lambda: real() + next(minutes) * 60_000_000_000
    deadline = time.monotonic() + 30
    while srv.duty.throttled == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert srv.duty.throttled == 1 and srv.thread.is_alive()
    srv.close()
    assert not srv.thread.is_alive()


def test_subscribe_pushes_state_notifications(port):
    path, *_ = port()
    with Client(path) as c:
        assert c.call("subscribe", rate_hz=50) == {"rate_hz": 50.0}
        ticks = [c.next_notification()["params"]["tick"] for _ in range(5)]
        assert ticks == sorted(ticks) and ticks[-1] > ticks[0]
        c.call("unsubscribe")


def test_a_tick_longer_than_the_retries_answers_the_last_consistent_state():
    """A loop mid-tick for longer than record_copy retries (4 ms) gets the previous tick, not 'no tick yet'."""
    rec = np.zeros(1, record_view_dtype(ring_dtype(0)))
    view = LoopView(rec, _Safety(), "pd-gravity", "tuned", lambda *a, **k: None)
    assert view.snapshot() is None                 # before the first tick
    view.begin, rec["tick"], view.end = 7, 7, 7
    assert view.snapshot()["tick"] == 7
    view.begin, rec["tick"] = 8, 8                 # tick 8 being written, and it stays so (a slow tick)
    assert view.snapshot()["tick"] == 7
    view.end = 8
    assert view.snapshot()["tick"] == 8


@pytest.mark.parametrize("helper_priority", [1, 0])
def test_the_port_thread_runs_below_the_loops_priority_and_off_its_cpu(helper_priority):
    """Started after the loop's setup_realtime (as in the daemon), the port's thread runs at
    realtime.helper_priority (SCHED_FIFO below the loop: no normal process preempts it while it holds the
    GIL; 0: SCHED_OTHER) on the process's CPUs but the loop's: at the loop's FIFO priority a busy port
    thread held a shared CPU from the loop, and on its CPU between ticks it evicts the loop's caches.
    Threads it would start run at normal policy (SCHED_RESET_ON_FORK)."""
    r = helper_threads_under_a_realtime_main("port", helper_priority)
    assert r["own"] == r["want_own"] and r["others"] == [], r
