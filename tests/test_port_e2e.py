"""End to end: ``stoftsmc run --control SOCK`` (holding, no case) against ``stoftsmc simdrive`` on the built-in bus.

One daemon serves the whole module (start-up costs tens of seconds on a loaded host); the
tests run in file order against it and the last one shuts it down through the port, then
checks the log: every q_ref step within one tick of the jerk limit, ``/stoftsmc/commands``
present, ``replay --check`` bit exact. Timing is never asserted; states, counts and bounds are.
"""

from __future__ import annotations

import math
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.port.client import Client, RemoteError
from stoftsmc_daemon.port.protocol import (
    INVALID_PARAMS,
    INVALID_REQUEST,
    METHOD_NOT_FOUND,
    OUTSIDE_LIMITS,
    PARSE_ERROR,
    REFUSED_IN_STATE,
)
from tests.helpers.daemon_run import E2E_H, REPO, Sim, _cli, _env, daemon_config, wait_for_state

pytestmark = pytest.mark.slow
DEG = math.pi / 180.0
VMAX, AMAX, JMAX = 0.5, 1.0, 10.0          # control.max_* of these runs


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("port")
    # The rigid undelayed plant of daemon_config with the undelayed law (the delay-compensated one
    # diverged on joint 6 holding at 4 ms here), and gentle motion limits: a loaded host's skipped
    # ticks under a 4 rad/s² motion sent the wrist's law into overspeed at 1 ms.
    cfg = daemon_config(tmp, **{"controller.law": "pd-gravity",
                                "control.max_velocity": VMAX, "control.max_acceleration": AMAX,
                                "control.max_jerk": JMAX,
                                # set_gains: PD at half the stiffness of the config's gain set (tuned)
                                "gains.soft": {"pd": {"Kp": [1000.0, 1000.0, 750.0, 150.0, 150.0, 50.0],
                                                      "Kd": [75.0, 75.0, 50.0, 5.0, 5.0, 1.5]}},
                                # the live Foxglove view on too (any free port): the port's runs with it
                                "telemetry.foxglove": {"host": "127.0.0.1", "port": 0, "rate_hz": 50}})
    sock = str(tmp / "arm.sock")
    sim = Sim(cfg)
    proc = subprocess.Popen(_cli("run", "--config", cfg, "--log-dir", tmp / "logs", "--control", sock),
                            cwd=REPO, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    state = wait_for_state(sock, proc, lambda st: st.get("tick", -1) > 0.5 / E2E_H)   # past the start-up
    if state is None or proc.poll() is not None:
        proc.kill()
        out, err = proc.communicate()
        sim.stop()
        pytest.fail(f"daemon with --control did not come up: {out}\n{err}")
    info = {"sock": sock, "proc": proc, "tmp": tmp, "sim": sim, "h": E2E_H, "cfg": cfg}
    yield info
    if proc.poll() is None:
        proc.kill()
    if proc.stdout is not None and not proc.stdout.closed:
        out, err = proc.communicate()
        print("daemon:", "\n".join(x for x in out.splitlines() if not x.startswith("|")), err[-3000:])
    sim.stop()


def _settle(c: Client, mid: int, timeout: float = 30.0) -> dict:
    r = c.call("wait", motion_id=mid, timeout_s=timeout)
    assert r["status"] == "done", (r, c.call("state"))
    return c.call("state")


def test_hello_and_state(daemon):
    with Client(daemon["sock"]) as c:
        h = c.call("hello")
        assert h["protocol"] == 1 and len(h["joints"]) == 6 and h["operator"] is True
        assert len(h["limits"]["lower"]) == 6 and h["limits"]["velocity"] == [VMAX] * 6
        s = c.call("state")
        assert s["state"] == "RUN" and s["mode"] == "HOLDING" and s["fault"] is None and len(s["q"]) == 6


def test_move_to_reaches_its_target_and_holds(daemon):
    with Client(daemon["sock"]) as c:
        q0 = np.array(c.call("state")["q_ref"])
        target = q0 + np.array([0.2, -0.15, 0.1, 0.2, -0.2, 0.2])
        m = c.call("move_to", q=target.tolist())
        assert m["ticks_to_start"] <= 64
        _settle(c, m["motion_id"])
        t0 = time.monotonic()
        while True:                      # the arm settles on the held target
            s = c.call("state")
            err = np.abs(np.array(s["q"]) - target).max()
            if err < 0.01 * DEG or time.monotonic() - t0 > 10.0:
                break
            time.sleep(0.05)
        print(f"move_to: |q - target| max {err / DEG:.5f} deg {time.monotonic() - t0:.2f} s after the motion's end")
        assert s["mode"] == "HOLDING"
        np.testing.assert_allclose(s["q_ref"], target, rtol=0, atol=1e-12)
        assert err < 0.01 * DEG
        held = []                        # and holds it (measurement noise: judge the samples' median)
        for _ in range(10):
            time.sleep(0.05)
            held.append(np.abs(np.array(c.call("state")["q"]) - target).max())
        print(f"move_to: holding, max|q - target| median {np.median(held) / DEG:.5f} deg, "
              f"max {np.max(held) / DEG:.5f} deg over 10 samples in 0.5 s")
        assert np.median(held) < 0.01 * DEG


def test_move_to_mid_follow_replaces_it(daemon):
    with Client(daemon["sock"]) as c:
        q0 = np.array(c.call("state")["q_ref"])
        pts = [{"t": 2.5, "q": (q0 + 0.2).tolist()}, {"t": 5.0, "q": q0.tolist()}]
        f = c.call("follow", points=pts)
        time.sleep(1.2)
        target = q0 - 0.1
        m = c.call("move_to", q=target.tolist())
        assert m["k_start"] > f["k_start"]
        w = c.call("wait", motion_id=f["motion_id"], timeout_s=5)
        assert w["status"] == "replaced"
        s = _settle(c, m["motion_id"])
        np.testing.assert_allclose(s["q_ref"], target, rtol=0, atol=1e-12)
        daemon["replaced_at"] = m["k_start"]


def test_stream_stopped_decelerates_and_holds(daemon):
    with Client(daemon["sock"]) as c:
        q = np.array(c.call("state")["q_ref"])
        v = np.array([0.2, 0, 0, 0, 0, -0.2])
        last, refused = None, 0
        for _ in range(40):                        # 100 Hz for 0.4 s, then the client goes silent
            q = q + v * 0.01
            try:
                last = c.call("stream", q=q.tolist(), v=v.tolist())
            except RemoteError as exc:             # ruckig found no profile for that one: the last one stands
                assert exc.code == OUTSIDE_LIMITS and "no jerk-limited motion" in exc.message
                refused += 1
            time.sleep(0.01)
        print(f"stream: {40 - refused} setpoints taken, {refused} refused")
        assert last is not None and refused <= 4
        # timeout 0.1 s plus the stop from at most VMAX at AMAX with its jerk phases
        bound = 0.1 + VMAX / AMAX + 2 * AMAX / JMAX
        time.sleep(bound + 0.2)
        s1 = c.call("state")
        time.sleep(0.2)
        s2 = c.call("state")
        assert s2["mode"] == "HOLDING", s2["motion"]
        assert np.abs(s1["v_ref"]).max() == 0.0 and s1["q_ref"] == s2["q_ref"]
        daemon["stream_last"] = last["k_start"]


def test_lease_holder_disconnect_holds(daemon):
    a = Client(daemon["sock"])
    q0 = np.array(a.call("state")["q_ref"])
    a.call("move_to", q=(q0 + 0.5).tolist(), limits={"velocity": 0.2})
    with Client(daemon["sock"]) as b:
        with pytest.raises(RemoteError) as busy:
            b.call("move_to", q=q0.tolist())
        assert busy.value.code == -32003
        time.sleep(0.3)
        a.close()                                   # the holder leaves mid-motion
        time.sleep(1.5)
        s = b.call("state")
        assert s["motion"]["kind"] == "hold" and s["mode"] == "HOLDING" and s["lease"] is None
        assert 0.01 < s["q_ref"][0] - q0[0] < 0.2   # stopped on the way, well short of +0.5
        assert np.abs(s["v_ref"]).max() == 0.0


def _raw(sock: str, line: bytes) -> dict:
    with Client(sock) as c:
        c.send_line(line)
        return c.read_message()


@pytest.mark.parametrize("line, code", [
    (b"{not json\n", PARSE_ERROR),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":[NaN,0,0,0,0,0]}}\n', PARSE_ERROR),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":[Infinity,0,0,0,0,0]}}\n', PARSE_ERROR),
    (b'[1,2]\n', INVALID_REQUEST),
    (b'{"jsonrpc":"1.0","id":1,"method":"state"}\n', INVALID_REQUEST),
    (b'{"jsonrpc":"2.0","id":1,"method":"fly"}\n', METHOD_NOT_FOUND),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":"home"}}\n', INVALID_PARAMS),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":[0,0,0]}}\n', INVALID_PARAMS),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":[0,0,0,0,0,true]}}\n', INVALID_PARAMS),
    (b'{"jsonrpc":"2.0","id":1,"method":"move_to","params":{"q":[9,0,0,0,0,0]}}\n', OUTSIDE_LIMITS),
    (b'{"jsonrpc":"2.0","id":1,"method":"follow","params":{"points":[{"t":1,"q":[0,0,0,0,0,0]},'
     b'{"t":0.5,"q":[0,0,0,0,0,0]}]}}\n', OUTSIDE_LIMITS),
    (b'{"jsonrpc":"2.0","id":1,"method":"follow","params":{"points":[{"t":-1,"q":[0,0,0,0,0,0]}]}}\n', OUTSIDE_LIMITS),
    (b'{"jsonrpc":"2.0","id":1,"method":"subscribe","params":{"rate_hz":1e9}}\n', INVALID_PARAMS),
])
def test_bad_input_gets_an_error(daemon, line, code):
    r = _raw(daemon["sock"], line)
    assert r["error"]["code"] == code, r
    assert "Traceback" not in r["error"]["message"]


def test_hostile_clients_leave_the_loop_running(daemon):
    sock = daemon["sock"]
    # a 10 MB line: an error and the connection closed
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock)
    s.settimeout(10)
    sent = 0
    try:
        while sent < 10_000_000:
            sent += s.send(b"x" * 65536)
    except OSError:
        pass
    got = b""
    try:
        while True:
            d = s.recv(65536)
            if not d:
                break
            got += d
    except OSError:
        pass
    s.close()
    assert b"longer than 65536 bytes" in got
    # a subscriber that never reads, and 1000 connection attempts
    lazy = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lazy.connect(sock)
    lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    lazy.sendall(b'{"jsonrpc":"2.0","id":1,"method":"subscribe","params":{"rate_hz":1000}}\n')
    refused = 0
    for _ in range(1000):
        c = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            c.connect(sock)
        except OSError:
            refused += 1
        c.close()
    time.sleep(3.0)
    with Client(sock) as c:
        st = c.call("state")
    lazy.close()
    assert st["state"] == "RUN" and st["fault"] is None
    print(f"hostile: 10 MB line closed, {refused} of 1000 connects refused by the backlog, state {st['state']}, "
          f"timing {st['timing']}")


def test_set_gains_while_holding_refused_while_moving(daemon):
    with Client(daemon["sock"]) as c:
        _settle(c, c.call("hold")["motion_id"])
        r = c.call("set_gains", name="soft")
        assert (r["gains"], r["previous"], r["changed"]) == ("soft", "tuned", ["g"])
        s = c.call("state")
        assert s["gains"] == "soft" and s["tick"] >= r["k_start"] and s["mode"] == "HOLDING"
        m = c.call("move_to", q=(np.array(s["q_ref"]) + 0.05).tolist())
        with pytest.raises(RemoteError) as err:
            c.call("set_gains", name="tuned")
        assert err.value.code == REFUSED_IN_STATE and "mode MOVING" in err.value.message
        _settle(c, m["motion_id"])
        back = c.call("set_gains", name="tuned")
        assert back["previous"] == "soft" and back["k_start"] > r["k_start"]
        daemon["switches"] = [(r["k_start"], "soft"), (back["k_start"], "tuned")]


def test_shutdown_then_the_log(daemon):
    with Client(daemon["sock"]) as c:
        assert c.call("shutdown") == {"stopping": True}
    out, err = daemon["proc"].communicate(timeout=120)
    assert daemon["proc"].returncode == 0, err
    assert "Traceback" not in err
    files = [line.split("log: ", 1)[1] for line in out.splitlines() if line.startswith("log: ")]
    run = read_log(files)
    c, h = run.cycles, daemon["h"]
    jmax, amax = JMAX, AMAX
    gap = np.diff(c["tick"]).astype(float)[:, None]     # an overrun skips ticks: the reference moves on
    da = (np.abs(np.diff(c["a_ref"], axis=0)) / gap).max(axis=1)
    dv = (np.abs(np.diff(c["v_ref"], axis=0)) / gap).max()
    print(f"log: {len(c['tick'])} ticks, max |Δa_ref| {da.max():.4g} rad/s² per tick (jerk limit x h = {jmax * h:g}), "
          f"{int((gap > 1).sum())} skips")
    assert da.max() <= jmax * h * (1 + 1e-6)
    assert dv <= amax * h * (1 + 1e-6)
    cmds = [e for e in run.events if e["kind"] == "command"]
    methods = {e["data"]["method"] for e in cmds}
    assert {"move_to", "follow", "stream", "shutdown", "disconnect"} <= methods, methods
    assert all("uid" in e["data"] and "pid" in e["data"] for e in cmds)
    from mcap.reader import make_reader

    with open(files[0], "rb") as fh:
        topics = {ch.topic for ch in make_reader(fh).get_summary().channels.values()}
    assert "/stoftsmc/commands" in topics
    chk = subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "replay", "--check", *files],
                         capture_output=True, text=True, cwd=REPO, env=_env())
    assert chk.returncode == 0, chk.stdout + chk.stderr
    # set_gains: each switch logged with the tick it took effect, re-run there by --check (above);
    # the first one's tick moved one later, the re-run's torque differs at the logged switch tick
    switches = [(e["data"]["tick"], e["data"]["gains"]) for e in run.events if e["kind"] == "gains"]
    assert switches == daemon["switches"]
    from stoftsmc_daemon.config import load_config
    from stoftsmc_daemon.control.controller import torque_rate_limit

    step_max = torque_rate_limit(load_config(daemon["cfg"]), 6) * h    # N·m per tick
    for k, name in switches:
        i = int(np.searchsorted(c["tick"], k))
        step = np.abs(c["tau"][i] - c["tau"][i - 1]) / (c["tick"][i] - c["tick"][i - 1])
        print(f"set_gains {name} at tick {k}: |Δtau| {np.round(step, 5)} N·m (rate limit {np.round(step_max, 3)} "
              f"per tick); the ticks around: {np.round(np.abs(np.diff(c['tau'][i - 3:i + 3], axis=0)).max(), 5)}")
        assert np.all(step <= step_max * (1 + 1e-9))
    from tests.helpers.tamper import event, tamper

    def later(ev):
        return {**ev, "tick": ev["tick"] + 1, "data": {**ev["data"], "tick": ev["data"]["tick"] + 1}}
    edit = event("gains", later)
    bad = daemon["tmp"] / "switch-moved.mcap"
    tamper(files[0], bad, edit)
    assert len(edit.done) == 1 and len(files) == 1
    chk = subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "replay", "--check", str(bad)],
                         capture_output=True, text=True, cwd=REPO, env=_env())
    assert chk.returncode == 1 and f"MISMATCH at tick {switches[0][0]} field " in chk.stderr, chk.stdout + chk.stderr

