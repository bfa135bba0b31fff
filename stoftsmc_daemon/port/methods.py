"""[non-RT] The command port's methods: checks, the lease, planning and the hand-over; one call per request.

Reads (``hello``, ``state``, ``subscribe``, ``unsubscribe``, ``wait``, ``release``) are open to
anyone who can open the socket; motion (``move_to``, ``follow``, ``stream``, ``hold``) needs an
operator and the lease; ``reset_faults``, ``set_gains`` and ``shutdown`` need an operator.
``wait``, ``reset_faults`` and the motions answer later: they return a :class:`Deferred` the server polls.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..reference.kinds import Hold
from ..safety import State
from .commander import Commander
from .handover import GainHandOver, LiveReference
from .lease import Lease, Peer
from .motion import Motion
from .planner import Planner, finite_vector
from .protocol import (
    INVALID_PARAMS,
    OVERLOADED,
    PROTOCOL_VERSION,
    REFUSED_IN_STATE,
    TIMEOUT,
    PortError,
    number,
    only,
    string,
)
from .view import LoopView

MAX_POINTS = 10_000          # follow: waypoints per request
STREAM_MIN_INTERVAL_S = 0.002  # stream setpoints closer than this are refused (overloaded)


@dataclass
class Deferred:
    """A reply computed later: ``poll()`` returns the result, raises PortError, or returns None (not yet);
    the server polls it every ``poll_s`` at most."""

    poll: Callable[[], Any]
    poll_s: float = 0.002


class Methods:
    def __init__(self, view: LoopView, ref: LiveReference, planner: Planner, lease: Lease, *,
                 stream_timeout_s: float, on_disconnect: str, gain_sets: list[str],
                 gains: GainHandOver | None = None, switch: Callable[[str, str], Any] | None = None):
        self.view, self.ref, self.planner, self.lease = view, ref, planner, lease
        self.cmd = Commander(ref, view.running)
        self.stream_timeout_s, self.on_disconnect = stream_timeout_s, on_disconnect
        self.gain_sets = gain_sets
        self.gains, self.switch = gains, switch    # set_gains: the tick's slot, and (old, new) -> prepared switch
        self.motions: dict[int, Motion] = {}
        self._last_stream = 0.0
        self.table: dict[str, Callable[[Peer, dict], Any]] = {
            "hello": self.hello, "state": self.state, "wait": self.wait, "release": self.release,
            "move_to": self.move_to, "follow": self.follow, "stream": self.stream, "hold": self.hold,
            "reset_faults": self.reset_faults, "set_gains": self.set_gains, "shutdown": self.shutdown,
        }

    # ------------------------------------------------------------------ reads
    def hello(self, p: Peer, params: dict) -> dict:
        only(params, (), "hello")
        pl = self.planner
        return {"protocol": PROTOCOL_VERSION, "server": "stoftsmc", "joints": pl.names,
                "limits": {"lower": pl.lower.tolist(), "upper": pl.upper.tolist(),
                           "velocity": pl.maxima[0].tolist(), "acceleration": pl.maxima[1].tolist(),
                           "jerk": pl.maxima[2].tolist()},
                "h": pl.h, "stream_timeout_ms": self.stream_timeout_s * 1000.0, "gain_sets": self.gain_sets,
                "operator": self.lease.is_operator(p), "uid": p.uid}

    def state(self, p: Peer, params: dict) -> dict:
        only(params, (), "state")
        return self.state_now()

    def state_now(self) -> dict:
        s = self.view.snapshot() or {"tick": -1, "state": self.view.safety.state.name}
        act = self.ref.active
        moving = act is not None and self.ref.k < act.done_at()
        st = s["state"]
        s["mode"] = ("MOVING" if moving else "HOLDING") if st == "RUN" else st
        s["motion"] = None if act is None else {"motion_id": act.motion_id, "kind": act.kind, "done": not moving,
                                                "k_start": act.k_start, "k_done": act.done_at()}
        s["lease"] = self.lease.holder
        return s

    def wait(self, p: Peer, params: dict) -> Deferred:
        only(params, ("motion_id", "timeout_s"), "wait")
        mid = params.get("motion_id")
        if isinstance(mid, bool) or not isinstance(mid, int) or mid not in self.motions:
            raise PortError(INVALID_PARAMS, f"motion_id: no motion {mid!r} was started on this port")
        timeout = number(params, "timeout_s", lo=0.0, hi=86400.0, default=60.0)
        end = time.monotonic() + timeout
        m = self.motions[mid]

        def poll():
            act = self.ref.active
            if act is not m and act is not None and act.motion_id > mid:
                return {"motion_id": mid, "status": "replaced", "by": act.motion_id, "tick": self.ref.k}
            if self.ref.k >= m.done_at():
                return {"motion_id": mid, "status": "done", "tick": self.ref.k}
            if not self.view.running():
                return {"motion_id": mid, "status": "stopped", "tick": self.ref.k}
            if time.monotonic() >= end:
                raise PortError(TIMEOUT, f"wait: motion {mid} not done within {timeout:g} s")
            return None
        return Deferred(poll)

    def release(self, p: Peer, params: dict) -> dict:
        only(params, (), "release")
        return {"released": self.lease.release(p)}

    # ------------------------------------------------------------------ motion
    def _start(self, p: Peer, method: str, build) -> Deferred:
        """Answered once the loop adopted the motion (a tick or two): the port serves its other clients
        meanwhile. Planned after the motion in flight, if any, from the state that one commands."""
        self.lease.check(p, method)
        pend = None

        def poll():
            nonlocal pend
            if pend is None:
                if self.cmd.busy():
                    return None
                self.lease.check(p, method)      # again: another client's motion may have taken the lease
                pend = self.cmd.begin(build)
            m = pend.poll()
            if m is None:
                return None
            self.lease.take(p)             # only a motion that started takes the lease
            self.motions[m.motion_id] = m
            if len(self.motions) > 1000:
                for k in sorted(self.motions)[:-500]:
                    del self.motions[k]
            return {"motion_id": m.motion_id, "k_start": m.k_start, "duration": m.duration,
                    "ticks_to_start": self.cmd.last_round_trip_ticks}
        return Deferred(poll, poll_s=0.0002)      # the loop answers within ticks: poll as the wait did

    def move_to(self, p: Peer, params: dict) -> Deferred:
        only(params, ("q", "limits"), "move_to")
        q = finite_vector(params.get("q"), self.planner.n, "q")
        lims = params.get("limits")
        if lims is not None:
            if not isinstance(lims, dict):
                raise PortError(INVALID_PARAMS, f"limits: expected an object, got {type(lims).__name__}")
            only(lims, ("velocity", "acceleration", "jerk"), "limits")
            lims = {k: (finite_vector(v, self.planner.n, f"limits.{k}") if isinstance(v, list)
                        else number(lims, k)) for k, v in lims.items() if v is not None}
        return self._start(p, "move_to", lambda s: self.planner.move_to(s, q, lims))

    def follow(self, p: Peer, params: dict) -> Deferred:
        only(params, ("points",), "follow")
        pts = params.get("points")
        if not isinstance(pts, list) or not pts:
            raise PortError(INVALID_PARAMS, "points: expected a non-empty list of {t, q, v?, a?}")
        if len(pts) > MAX_POINTS:
            raise PortError(INVALID_PARAMS, f"points: at most {MAX_POINTS} per request, got {len(pts)}")
        n, clean = self.planner.n, []
        for i, pt in enumerate(pts):
            if not isinstance(pt, dict):
                raise PortError(INVALID_PARAMS, f"points[{i}]: expected an object {{t, q, v?, a?}}")
            only(pt, ("t", "q", "v", "a"), f"points[{i}]")
            c = {"t": number(pt, "t"), "q": finite_vector(pt.get("q"), n, f"points[{i}].q")}
            for key in ("v", "a"):
                if pt.get(key) is not None:
                    c[key] = finite_vector(pt[key], n, f"points[{i}].{key}")
            clean.append(c)
        return self._start(p, "follow", lambda s: self.planner.follow(s, clean))

    def stream(self, p: Peer, params: dict) -> Deferred:
        only(params, ("q", "v"), "stream")
        n = self.planner.n
        q = finite_vector(params.get("q"), n, "q")
        v = finite_vector(params["v"], n, "v") if params.get("v") is not None else np.zeros(n)
        now = time.monotonic()
        if now - self._last_stream < STREAM_MIN_INTERVAL_S:
            raise PortError(OVERLOADED, f"stream: setpoints closer than {STREAM_MIN_INTERVAL_S * 1000:g} ms apart "
                            "are refused")
        self._last_stream = now
        return self._start(p, "stream", lambda s: self.planner.stream(s, q, v, self.stream_timeout_s))

    def hold(self, p: Peer, params: dict) -> Deferred:
        only(params, (), "hold")
        return self._start(p, "hold", lambda s: self.planner.stop(s, "hold"))

    def on_leave(self, p: Peer) -> str | None:
        """The lease holder left: hold (default) or let the motion finish. Returns what was done."""
        if not self.lease.release(p):
            return None
        if self.on_disconnect == "finish" or not self.view.running():
            return "finish"
        try:
            self.cmd.start(lambda s: self.planner.stop(s, "hold"))
        except PortError as exc:
            return f"hold not started: {exc.message}"
        return "hold"

    # ------------------------------------------------------------------ operator
    def reset_faults(self, p: Peer, params: dict) -> Deferred:
        """From FAULT only: the loop re-runs the enable sequence (gravity hold, then the brakes release)
        and holds the measured pose; answered once the daemon is back in RUN."""
        only(params, ("timeout_s",), "reset_faults")
        self.lease.require_operator(p, "reset_faults")
        view = self.view
        if view.safety.state != State.FAULT:
            raise PortError(REFUSED_IN_STATE, f"reset_faults: only from FAULT (state {view.safety.state.name})")
        timeout = number(params, "timeout_s", lo=0.0, hi=600.0, default=30.0)
        end = time.monotonic() + timeout
        view.reset_request = f"reset_faults by uid {p.uid} pid {p.pid}"

        def poll():
            if view.reset_request is None and view.safety.state == State.RUN and view.end >= self.ref.k >= 0:
                return {"state": "RUN", "tick": self.ref.k}
            if time.monotonic() >= end:
                raise PortError(TIMEOUT, f"reset_faults: not back in RUN within {timeout:g} s")
            return None
        return Deferred(poll)

    def set_gains(self, p: Peer, params: dict) -> dict:
        """Only while holding in RUN: the law runs on gain set ``name`` from a tick boundary on, its state
        carried over (bumpless up to the torque-rate limit); answered with that tick (``k_start``)."""
        only(params, ("name",), "set_gains")
        self.lease.require_operator(p, "set_gains")
        name = string(params, "name")
        if name not in self.gain_sets:
            raise PortError(INVALID_PARAMS, f"name: no gain set {name!r} (have {', '.join(self.gain_sets)})")
        if self.gains is None or self.switch is None:
            raise PortError(REFUSED_IN_STATE, "set_gains: this port has no controller to switch")
        self._require_holding()
        old = self.view.gains
        switch = self.switch(old, name)          # prepared here: the tick only copies
        number = self.gains.post(switch)
        h = self.ref.h
        ok = self.gains.answer(number, timeout_s=100 * h + 0.1)
        if ok is None:                           # the loop stopped ticking: withdraw it
            self.gains.item = None
            ok = self.gains.answer(number, timeout_s=2 * h)
        if not ok:
            raise PortError(REFUSED_IN_STATE, f"set_gains: only while holding (state {self.view.safety.state.name})")
        k = self.gains.taken_tick
        self.view.gains = name
        self.view.event("info", "gains", f"gains {name} from tick {k} (were {old})", k,
                        {"gains": name, "previous": old, "tick": k})
        return {"gains": name, "previous": old, "k_start": k, "changed": switch.changes}

    def _require_holding(self) -> None:
        """REFUSED_IN_STATE unless the loop runs (RUN, no stop asked) and no motion is in progress."""
        st = self.view.safety.state
        if st != State.RUN or self.view.stop_request is not None:
            raise PortError(REFUSED_IN_STATE, f"set_gains: only while holding (state "
                            f"{'STOPPING' if st == State.RUN else st.name})")
        act, k = self.ref.active, self.ref.k
        if act is not None and k < act.done_at():
            raise PortError(REFUSED_IN_STATE, f"set_gains: only while holding (mode MOVING: {act.kind} motion "
                            f"{act.motion_id} until tick {act.done_at()})")
        if act is None and not isinstance(self.ref.initial, Hold):
            raise PortError(REFUSED_IN_STATE, "set_gains: only while holding (mode MOVING: the run's own reference "
                            "is in force; send hold first)")

    def shutdown(self, p: Peer, params: dict) -> dict:
        only(params, (), "shutdown")
        self.lease.require_operator(p, "shutdown")
        self.view.stop_request = f"shutdown by uid {p.uid} pid {p.pid} on the command port: controlled stop"
        return {"stopping": True}
