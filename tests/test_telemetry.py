"""The live Foxglove view, with a real WebSocket client speaking ``foxglove.websocket.v1``.

A thread plays the loop (fills the record, writes the view's two ints); the client subscribes to
``/joint_states`` and ``/stoftsmc/cycle``, decodes the binary messages' CDR with
``mcap-ros2-support`` from the advertised schema, and checks names and values follow the "arm".
"""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("foxglove", reason="extra telemetry (foxglove-sdk) not installed")
websockets = pytest.importorskip("websockets")

from mcap_ros2._dynamic import generate_dynamic  # noqa: E402

from stoftsmc_daemon.log.schema import record_view_dtype, ring_dtype  # noqa: E402
from stoftsmc_daemon.port.view import LoopView  # noqa: E402
from stoftsmc_daemon.safety import Cause, State  # noqa: E402
from stoftsmc_daemon.telemetry import Foxglove, FoxgloveSection  # noqa: E402

NAMES = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
H = 0.001


class _Safety:
    state, cause, reason = State.RUN, Cause.NONE, ""


def _arm(k: int) -> np.ndarray:
    return 0.1 * np.sin(2 * np.pi * 0.5 * k * H + np.arange(6))


async def _client(port: int, n: int) -> list[tuple[str, object, int]]:
    """Subscribe to both topics, return (topic, decoded message, tick-or-None) for the first n messages."""
    # foxglove-sdk names the foxglove.websocket.v1 protocol "foxglove.sdk.v1" (same messages); offer both
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
        channels: dict[int, dict] = {}
        while not {"/joint_states", "/stoftsmc/cycle"} <= {c["topic"] for c in channels.values()}:
            msg = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(msg, str):
                m = json.loads(msg)
                if m.get("op") == "advertise":
                    channels.update({c["id"]: c for c in m["channels"]})
        subs, decoders = {}, {}
        wanted = [c for c in channels.values() if c["topic"] in ("/joint_states", "/stoftsmc/cycle")]
        for sid, c in enumerate(wanted):
            subs[sid] = c
            decoders[sid] = generate_dynamic(c["schemaName"], c["schema"])[c["schemaName"]]
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": s, "channelId": c["id"]}
                                                                      for s, c in subs.items()]}))
        out = []
        while len(out) < n:
            msg = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(msg, bytes) and msg[0] == 0x01:       # opcode 1: message data
                sid, = struct.unpack_from("<I", msg, 1)
                decoded = decoders[sid](msg[1 + 4 + 8:])
                out.append((subs[sid]["topic"], decoded))
        return out


def test_joint_states_and_cycles_follow_the_arm_live():
    rec = np.zeros(1, record_view_dtype(ring_dtype(0)))
    view = LoopView(rec, _Safety(), "sto-ftsmc", "tuned", lambda *a, **k: None)
    stop = threading.Event()

    def loop():
        k = 0
        t0 = time.monotonic()
        while not stop.is_set():
            view.begin = k
            q = _arm(k)
            r = rec[0]
            r["tick"], r["t"], r["q"], r["v"], r["tau"] = k, k * H, q, 2 * q, 3 * q
            view.end = k
            k += 1
            time.sleep(max(0.0, t0 + k * H - time.monotonic()))

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    fox = Foxglove(FoxgloveSection(port=0, rate_hz=50), view, NAMES).start()
    origin = fox.origin
    try:
        got = asyncio.run(_client(fox.port, 40))
    finally:
        fox.close()
        stop.set()
        th.join()
    joints = [m for topic, m in got if topic == "/joint_states"]
    cycles = [m for topic, m in got if topic == "/stoftsmc/cycle"]
    assert len(joints) >= 10 and len(cycles) >= 10
    for js in joints:
        assert list(js.name) == NAMES
        q = np.array(js.position)
        k = round((js.header.stamp.sec * 10**9 + js.header.stamp.nanosec - origin) / 1e9 / H)
        np.testing.assert_allclose(q, _arm(k), rtol=0, atol=1e-15)      # the arm at the stamped tick
        np.testing.assert_array_equal(js.velocity, 2 * q)
        np.testing.assert_array_equal(js.effort, 3 * q)
    for cy in cycles:
        k = int(cy.tick)
        np.testing.assert_array_equal(cy.q, _arm(k))
        np.testing.assert_array_equal(cy.v, 2 * _arm(k))
    ticks = [int(c.tick) for c in cycles]
    assert ticks == sorted(ticks) and ticks[-1] - ticks[0] > 100       # it moved on with the arm
    first, last = np.array(joints[0].position), np.array(joints[-1].position)
    assert np.abs(last - first).max() > 1e-3                          # and the joint values with it


@pytest.mark.parametrize("helper_priority", [1, 0])
def test_the_live_views_threads_run_below_the_loops_priority_and_off_its_cpu(helper_priority):
    """Started after the loop's setup_realtime (as in the daemon), the Python publisher runs at
    realtime.helper_priority (SCHED_FIFO below the loop; 0: SCHED_OTHER) and the server's own threads
    (its runtime's: no Python, their work the viewers') at SCHED_OTHER, all on the process's CPUs but
    the loop's, not at its FIFO priority on its CPU."""
    from tests.helpers.realtime_main import helper_threads_under_a_realtime_main

    r = helper_threads_under_a_realtime_main("foxglove", helper_priority)
    assert r["own"] == r["want_own"], r
    assert r["others"] and all(t == r["normal"] for t in r["others"]), r
