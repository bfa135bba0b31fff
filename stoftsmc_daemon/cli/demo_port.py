"""``stoftsmc demo --via-port``: the demo driven through the command port, as an application would.

The daemon starts holding (no case) with ``--control SOCK``; this client then sends the case's
reference as ``follow`` waypoints (sampled every :data:`POINT_S` with their velocities and
accelerations, from the pose the daemon holds, the first one :data:`LEAD_S` after the start),
replaces it mid-motion with a gentle ``move_to`` back to that pose, waits until it holds, and
sends ``shutdown``. It prints each command's round trip and the tick it took effect; the figures
mark those ticks.
"""

from __future__ import annotations

import time

import numpy as np

POINT_S = 0.05          # s between follow waypoints
LEAD_S = 1.0            # s from rest to the first waypoint (the case's reference starts moving at once)
START_TIMEOUT_S = 120.0
MOVE_LIMITS = {"velocity": 0.5, "acceleration": 2.0, "jerk": 20.0}   # the replacing move_to: gentle


def drive(sock: str, cfg, case: str, duration: float) -> list[dict]:
    """Run the scripted session; returns [{method, t_sent (s from the first), rtt_ms, tick, result|error}]."""
    from ..model import RobotModel
    from ..port.client import Client, RemoteError
    from ..reference.kinds import make_reference

    t_end = time.monotonic() + START_TIMEOUT_S
    c = None
    while time.monotonic() < t_end:
        try:
            c = Client(sock, timeout=10)
            if c.call("state").get("tick", -1) > 0:
                break
            c.close()
            c = None
        except (OSError, RemoteError):
            c = None
        time.sleep(0.2)
    if c is None:
        raise RuntimeError(f"no daemon answered on {sock} within {START_TIMEOUT_S:g} s")
    log: list[dict] = []
    t0 = time.monotonic()

    def call(method: str, **params):
        sent = time.monotonic()
        entry: dict = {"method": method, "t_sent": sent - t0}
        try:
            res = c.call(method, **params)
            entry["result"] = res
        except RemoteError as exc:
            res = None
            entry["error"] = f"{exc.code} {exc.message}"
        entry["rtt_ms"] = (time.monotonic() - sent) * 1000.0
        entry["tick"] = (res or {}).get("k_start") if isinstance(res, dict) else None
        log.append(entry)
        print(f"demo: {method}: {entry['rtt_ms']:.2f} ms round trip"
              + (f", takes effect at tick {entry['tick']}" if entry["tick"] is not None else "")
              + (f", error {entry['error']}" if "error" in entry else ""), flush=True)
        return res

    with c:
        q0 = np.array(call("state")["q_ref"])
        ref = make_reference(cfg.cases[case].reference, q0, model=RobotModel.of_robot(cfg.robot), h=cfg.h)
        span = min(duration, cfg.cases[case].duration)
        times = np.arange(POINT_S, span + 1e-9, POINT_S)
        qs, vs, acs = ref.table(times)
        # the case's reference leaves rest with a step in velocity: reach its first point after LEAD_S
        points = [{"t": float(LEAD_S + t), "q": q.tolist(), "v": v.tolist(), "a": a.tolist()}
                  for t, q, v, a in zip(times, qs, vs, acs)]
        points.append({"t": float(LEAD_S + span + 1.0), "q": qs[-1].tolist()})     # then at rest, held
        call("follow", points=points)
        time.sleep(LEAD_S + 0.5 * span)                     # mid-motion: replace it
        m = call("move_to", q=q0.tolist(), limits=MOVE_LIMITS)
        if m is not None:
            call("wait", motion_id=m["motion_id"], timeout_s=60.0)
        time.sleep(0.5)
        call("shutdown")
    return log


def marks(log: list[dict], h: float) -> list[tuple[float, str]]:
    """(t s, label) of each motion command's first tick, for the figures."""
    return [(e["tick"] * h, f"{e['method']} (rtt {e['rtt_ms']:.1f} ms)") for e in log if e.get("tick") is not None]
