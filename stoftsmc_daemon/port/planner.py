"""[non-RT] Planning the command port's motions from a start state: ruckig, waypoints, stop, stream.

Every plan starts from ``(q, v, a)``, the commanded state at the tick the motion will start
(the previous motion's, :meth:`.motion.Motion.at_tick`), so it is continuous in position,
velocity and acceleration and its jerk stays within the limit. Limits:

* position: the robot's soft limits, else the URDF's (the limits :mod:`..safety` faults on);
* velocity, acceleration, jerk: ``control.max_velocity``, ``max_acceleration``, ``max_jerk``
  (per joint); a request may ask for lower ones, never higher.

A request that breaks a limit raises :class:`PlanError` naming the joint, the limit and the
values. ruckig (time-optimal, jerk-limited) plans ``move_to``, ``hold`` and ``stream``
offline (``Ruckig(n).calculate``, no control cycle), once per request.
"""

from __future__ import annotations

import math

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory

from . import motion as M
from .protocol import OUTSIDE_LIMITS, PortError

LIMIT_NAMES = ("velocity", "acceleration", "jerk")
_VIOLATION = {1: "below its lower position limit", 2: "above its upper position limit",
              3: "over the velocity limit", 4: "over the acceleration limit", 5: "over the jerk limit"}


class PlanError(PortError):
    def __init__(self, message: str):
        super().__init__(OUTSIDE_LIMITS, message)


class Planner:
    """lower, upper: rad (n,); vmax, amax, jmax: the configured maxima (n,); names: joint names; h: s."""

    def __init__(self, lower, upper, vmax, amax, jmax, names: list[str], h: float):
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.maxima = tuple(np.asarray(x, float) for x in (vmax, amax, jmax))
        self.names, self.h, self.n = list(names), float(h), len(names)
        self._otg = Ruckig(self.n)

    # ------------------------------------------------------------------ checks
    def limits(self, req: dict | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The request's ``limits`` {velocity?, acceleration?, jerk?} (scalars or per joint), each
        within the configured maxima; the maxima where not given."""
        out = list(self.maxima)
        for i, name in enumerate(LIMIT_NAMES):
            if req is None or req.get(name) is None:
                continue
            x = np.broadcast_to(np.asarray(req[name], float), (self.n,))
            for j in range(self.n):
                if not x[j] > 0.0:
                    raise PlanError(f"limits.{name}[{j}] ({self.names[j]}): expected > 0, got {x[j]:g}")
                if x[j] > self.maxima[i][j]:
                    raise PlanError(f"limits.{name}[{j}] ({self.names[j]}): {x[j]:g} is above the configured "
                                    f"maximum {self.maxima[i][j]:g} (control.max_{name})")
            out[i] = x.copy()
        return out[0], out[1], out[2]

    def check_target(self, q: np.ndarray, what: str = "q") -> None:
        for j in range(self.n):
            if not self.lower[j] <= q[j] <= self.upper[j]:
                raise PlanError(f"{what}[{j}] ({self.names[j]}): {q[j]:.6g} rad is outside the joint limits "
                                f"[{self.lower[j]:.6g}, {self.upper[j]:.6g}] rad")

    def check_motion(self, m: M.Motion, vmax, amax, jmax, what: str) -> None:
        kind, j, t = M.violation(m, m.duration, self.h, self.lower, self.upper, vmax, amax, jmax)
        if kind:
            q, v, a = m.state(t)
            val = {1: q[j], 2: q[j], 3: v[j], 4: a[j], 5: m.jerk(t, j)}[kind]
            lim = {1: self.lower[j], 2: self.upper[j], 3: vmax[j], 4: amax[j], 5: jmax[j]}[kind]
            raise PlanError(f"{what}: joint {j + 1} ({self.names[j]}) would be {_VIOLATION[kind]} at "
                            f"t = {t:.4f} s ({val:.6g} against {lim:.6g})")

    # ------------------------------------------------------------------ plans
    def _ruckig(self, start, target_q, target_v, lims, velocity_mode: bool) -> M.Motion:
        q0, v0, a0 = start
        inp = InputParameter(self.n)
        inp.current_position, inp.current_velocity, inp.current_acceleration = q0.tolist(), v0.tolist(), a0.tolist()
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = (x.tolist() for x in lims)
        if velocity_mode:
            inp.control_interface = ControlInterface.Velocity
            inp.target_velocity = [0.0] * self.n
        else:
            inp.target_position = target_q.tolist()
            inp.target_velocity = target_v.tolist()
        inp.target_acceleration = [0.0] * self.n
        traj = Trajectory(self.n)
        try:
            res = self._otg.calculate(inp, traj)
        except RuckigError as exc:       # ruckig's own numerical failures (rare, near-degenerate inputs)
            line = next((x for x in str(exc).splitlines() if x.strip()), "ruckig error")
            raise PlanError(f"no jerk-limited motion found to the target ({line.strip()[:120]})") from None
        if res not in (Result.Working, Result.Finished):
            raise PlanError(f"no motion within the limits reaches the target (ruckig: {res.name})")
        return M.from_ruckig(traj, "move_to")

    def move_to(self, start, q: np.ndarray, limits: dict | None = None) -> M.Motion:
        """Time-optimal, jerk-limited to ``q`` at rest."""
        self.check_target(q)
        lims = self.limits(limits)
        m = self._ruckig(start, q, np.zeros(self.n), lims, False)
        # the brake pre-phase (a start over a lower limit) may leave the position limits on the way
        self.check_motion(m, *(x * (1 + 1e-6) for x in self.maxima), what="move_to")
        return M.Motion(m.brk, m.coef, m.duration, "move_to")

    def stop(self, start, kind: str = "hold") -> M.Motion:
        """Decelerate within the configured maxima to rest, then hold where it stopped."""
        m = self._ruckig(start, None, None, self.maxima, True)
        return M.Motion(m.brk, m.coef, m.duration, kind)

    def stream(self, start, q: np.ndarray, v: np.ndarray, timeout_s: float) -> M.Motion:
        """Towards (q, v), moving on at v once there; ``timeout_s`` after the start, if no newer
        setpoint replaced it, it decelerates within the limits and holds (the deadman)."""
        self.check_target(q)
        for j in range(self.n):
            if abs(v[j]) > self.maxima[0][j]:
                raise PlanError(f"v[{j}] ({self.names[j]}): {v[j]:g} rad/s is above the configured maximum "
                                f"{self.maxima[0][j]:g} (control.max_velocity)")
        reach = self._ruckig(start, q, v, self.maxima, False)
        stop = self.stop(reach.state(timeout_s), "stream")
        m = M.splice(reach, timeout_s, stop, "stream")
        self.check_motion(m, *(x * (1 + 1e-6) for x in self.maxima), what="stream")
        return m

    def follow(self, start, points: list[dict]) -> M.Motion:
        """Timed waypoints ``[{t, q, v?, a?}]`` (t s from the motion's start, increasing, > 0):
        quintics from the start state, the semantics of ``--trajectory`` (v, a default 0)."""
        q0, v0, a0 = start
        m = len(points)
        times = np.zeros(m + 1)
        qs, vs, acs = (np.zeros((m + 1, self.n)) for _ in range(3))
        qs[0], vs[0], acs[0] = q0, v0, a0
        for i, p in enumerate(points, 1):
            times[i], qs[i] = p["t"], p["q"]
            vs[i] = p["v"] if p.get("v") is not None else 0.0
            acs[i] = p["a"] if p.get("a") is not None else 0.0
            if not times[i] > times[i - 1]:
                raise PlanError(f"points[{i - 1}].t: {times[i]:g} s is not after "
                                + ("the motion's start (0)" if i == 1 else f"points[{i - 2}].t ({times[i - 1]:g} s)"))
            self.check_target(qs[i], f"points[{i - 1}].q")
        if np.any(vs[-1] != 0.0) or np.any(acs[-1] != 0.0):
            raise PlanError(f"points[{m - 1}]: the last point must be at rest (v = a = 0), it is held")
        mo = M.hermite(times, qs, vs, acs)
        self.check_motion(mo, *self.maxima, what="follow")
        return mo


def finite_vector(x, n: int, what: str) -> np.ndarray:
    """``x`` as n finite floats, or a PortError (-32602) naming ``what``."""
    from .protocol import INVALID_PARAMS

    if not isinstance(x, (list, tuple)) or len(x) != n:
        raise PortError(INVALID_PARAMS, f"{what}: expected a list of {n} numbers, got "
                        + (f"{len(x)} items" if isinstance(x, (list, tuple)) else type(x).__name__))
    for i, e in enumerate(x):
        if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(e):
            raise PortError(INVALID_PARAMS, f"{what}[{i}]: expected a finite number, got {e!r}")
    return np.array(x, dtype=np.float64)
