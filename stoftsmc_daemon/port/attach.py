"""[non-RT] The daemon's side of the port: build it around the run's reference, log its commands, close it.

Every command (every method but ``state``) goes into the log as an event of kind ``command``
(the writer puts it on ``/stoftsmc/commands`` as well as ``/stoftsmc/events`` and ``/rosout``)
with the caller's uid and pid, the method, its parameters (large ones summarised so the event
fits its ring slot) and the result or error. A motion's event is stamped with the tick it took
effect (``k_start``); replay reads the references from the cycle records, so ``replay --check``
re-runs those ticks bit for bit.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import sys

import numpy as np

from stoftsmc_base.errors import InputError

from ..control.gain_switch import GainSwitch
from .handover import GainHandOver, LiveReference
from .lease import Lease
from .methods import Methods
from .planner import Planner
from .port_config import resolve_operators
from .protocol import INVALID_PARAMS, PortError
from .server import Server, listen_socket
from .view import LoopView

PARAMS_BYTES = 600            # logged params beyond this are summarised (the event slot holds 1020 bytes)
SWITCH_INTERVAL_S = 1e-4      # a port thread running Python gives the GIL back to the loop within this


def _summary(params: dict) -> dict:
    text = json.dumps(params, separators=(",", ":"), default=str)
    if len(text) <= PARAMS_BYTES:
        return params
    out: dict = {"sha256": hashlib.sha256(text.encode()).hexdigest(), "bytes": len(text)}
    pts = params.get("points")
    if isinstance(pts, list):
        out["points"] = len(pts)
        out["last"] = pts[-1] if len(json.dumps(pts[-1], default=str)) < 300 else "..."
    return out


class Port:
    """The running port: ``ref`` is what the loop samples; ``view`` what the loop updates."""

    def __init__(self, cfg, model, view: LoopView, path: str | None):
        """[start-up, before the drives are configured] Bind the socket, build the planner, warm its kernels."""
        c = cfg.control
        r = cfg.robot
        lower = r.soft_lower if r.soft_lower is not None else model.lower
        upper = r.soft_upper if r.soft_upper is not None else model.upper
        self.cfg = cfg
        self.view = view
        self.planner = Planner(lower, upper, c.max_velocity, c.max_acceleration, c.max_jerk, model.joint_names, cfg.h)
        uids, gids, self.warnings = resolve_operators(list(c.operators))
        self.lease = Lease(uids, gids)
        self._warm(0.5 * (self.planner.lower + self.planner.upper))
        try:
            self.listener, self.unlink = listen_socket(path)
        except (OSError, PortError) as exc:
            raise InputError(f"--control / control.socket {path}: cannot serve the command port "
                             f"({getattr(exc, 'strerror', None) or exc})") from None
        self.ref: LiveReference | None = None
        self.gains = GainHandOver()        # set_gains: the tick applies a prepared switch at its start
        self.server: Server | None = None
        self._old_switch = sys.getswitchinterval()

    def attach(self, ref0, ctrl) -> LiveReference:
        """[start-up, once the pose is measured] The reference the loop samples: ``ref0``, then the port's
        motions; ``ctrl``: the loop's controller, whose law ``set_gains`` switches."""
        c = self.cfg.control
        cfg = self.cfg
        self.ref = LiveReference(ref0, cfg.h)

        def switch(old: str, new: str) -> GainSwitch:
            """[non-RT] ``ctrl``'s law from gain set ``old`` to ``new``, prepared (applied by the tick)."""
            missing = cfg.gains(new).missing_for(type(ctrl.law))
            if missing:
                raise PortError(INVALID_PARAMS, f"name: gain set {new!r} has no {missing[0]} (law {ctrl.law_name} "
                                "reads it)")
            return GainSwitch(ctrl.law, cfg.gains(old), cfg.gains(new))

        self.methods = Methods(self.view, self.ref, self.planner, self.lease,
                               stream_timeout_s=c.stream_timeout_ms / 1000.0, on_disconnect=c.on_disconnect,
                               gain_sets=list(cfg.gain_sets), gains=self.gains, switch=switch)
        self.server = Server(self.listener, self.methods, self._log_command, unlink=self.unlink)
        return self.ref

    def hold_at(self, q0: np.ndarray, k0: int) -> None:
        """[non-RT, the loop stopped] After reset_faults: hold ``q0`` from tick ``k0`` on."""
        from .motion import constant

        assert self.ref is not None
        self.ref.active = constant(q0).started(self.methods.cmd.next_id(), k0, self.cfg.h)

    def start(self) -> Port:
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        if self.server is not None:
            self.server.start()
        return self

    def _warm(self, q0: np.ndarray) -> None:
        """Load every kernel the port uses (numba, ruckig) now, not between the drives' enable and the loop."""
        z = np.zeros_like(q0)
        self.planner.move_to((q0, z, z), q0)
        self.planner.stream((q0, z, z), q0, z, 0.1)
        self.planner.follow((q0, z, z), [{"t": 1.0, "q": q0}])
        ref = LiveReference(_Rest(q0), self.cfg.h)
        m = self.planner.stop((q0, z, z)).started(1, 0, self.cfg.h)
        ref.slot.post(m)
        qr, vr, ar = z.copy(), z.copy(), z.copy()
        for k in range(3):
            ref.sample(k * self.cfg.h, qr, vr, ar)

    def _log_command(self, peer, method, params, result, error) -> None:
        k = self.ref.k if self.ref is not None else 0
        tick = result.get("k_start", k) if isinstance(result, dict) else k
        outcome = ({"error": {"code": error.code, "message": error.message[:300]}} if error is not None
                   else {"result": result if len(json.dumps(result, default=str)) <= 300 else "..."})
        data = {"uid": peer.uid, "pid": peer.pid, "conn": peer.conn_id, "method": method,
                "params": _summary(params), **outcome}
        text = (f"{method} from uid {peer.uid} pid {peer.pid}: "
                + (f"error {error.code} {error.message[:200]}" if error is not None else "ok"))
        self.view.event("warning" if error is not None else "info", "command", text, max(0, int(tick)), data)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        else:
            self.listener.close()
            if self.unlink:
                with contextlib.suppress(OSError):
                    os.unlink(self.unlink)
        sys.setswitchinterval(self._old_switch)


class _Rest:
    """A stand-in initial reference for the warm-up: at rest at q0."""

    def __init__(self, q0):
        self.q0 = q0

    def sample(self, t, q, v, a):
        q[:] = self.q0
        v[:] = 0.0
        a[:] = 0.0
