"""Reference trajectories ``(x_r, ẋ_r, ẍ_r)`` in joint space (rad, rad/s, rad/s²).

Every reference starts at the measured pose ``q0`` with zero velocity, so a
controller switched on at rest sees no position step. :meth:`Reference.sample`
evaluates one time (per tick, in the daemon); :meth:`Reference.table` evaluates
a whole run at once (offline); both call the same formulas.

Kinds (``reference.kind`` in a case):

``sinusoid``
    ``q0 + A (1 − cos 2πft)``: smooth in position and velocity from rest.
``quintic``
    rest-to-rest quintic segments from ``q0`` through ``waypoints``, each
    ``segment_time`` long, then hold.
``csv``
    a file of timed waypoints, one ``t,q1,…,q6`` row per line (s, rad), ``#``
    comments; rest-to-rest quintics between them, from ``q0`` at ``t = 0``.
``hold``
    hold ``q0``.
``cartesian-circle``
    the tool traces a circle of ``radius`` (m) at ``frequency`` (Hz) about its
    start point, in the plane normal to world ``axis``; joint references by
    damped least-squares inverse kinematics (the paper's Case I used
    Jacobian-based IK), velocities and accelerations by differentiating them.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .config import ReferenceConfig
from .errors import ConfigError


class Reference:
    """A joint-space reference; subclasses implement :meth:`_eval` on a time column."""

    def __init__(self, q0: np.ndarray):
        self.q0 = np.array(q0, dtype=np.float64)
        self.n = len(self.q0)

    def _eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``t`` is ``(N, 1)``; return three ``(N, n)`` arrays."""
        raise NotImplementedError

    def table(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """References at every time in ``times`` (s), each ``(N, n)``."""
        return self._eval(np.asarray(times, dtype=np.float64).reshape(-1, 1))

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """References at ``t`` (s) written into ``q``, ``v``, ``a`` (each ``(n,)``)."""
        x, xd, xdd = self._eval(np.array([[t]]))
        q[:], v[:], a[:] = x[0], xd[0], xdd[0]


class Hold(Reference):
    def _eval(self, t):
        z = np.zeros((t.shape[0], self.n))
        return z + self.q0, z, z.copy()


class Sinusoid(Reference):
    def __init__(self, q0, amplitude, frequency):
        super().__init__(q0)
        self.A = np.asarray(amplitude, dtype=np.float64)
        self.w = 2.0 * np.pi * np.asarray(frequency, dtype=np.float64)

    def _eval(self, t):
        wt = self.w * t
        c, s = np.cos(wt), np.sin(wt)
        return self.q0 + self.A * (1.0 - c), self.A * self.w * s, self.A * self.w**2 * c


class TimedWaypoints(Reference):
    """Rest-to-rest quintics ``p(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` between timed joint waypoints."""

    def __init__(self, q0, times, points):
        super().__init__(q0)
        self.times = np.concatenate([[0.0], np.asarray(times, dtype=np.float64)])
        self.points = np.vstack([self.q0, np.asarray(points, dtype=np.float64)])
        if np.any(np.diff(self.times) <= 0):
            raise ConfigError("reference: waypoint times must increase strictly (and start after 0)")

    def _eval(self, t):
        tt = t[:, 0]
        i = np.clip(np.searchsorted(self.times, tt, side="right") - 1, 0, len(self.times) - 2)
        t0, t1 = self.times[i], self.times[i + 1]
        T = (t1 - t0)[:, None]
        tau = np.clip((tt - t0)[:, None] / T, 0.0, 1.0)
        d = self.points[i + 1] - self.points[i]
        p = tau**3 * (10 - 15 * tau + 6 * tau**2)
        dp = 30 * tau**2 * (1 - tau) ** 2 / T
        ddp = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2
        hold = (tt >= self.times[-1])[:, None]
        x = np.where(hold, self.points[-1], self.points[i] + d * p)
        return x, np.where(hold, 0.0, d * dp), np.where(hold, 0.0, d * ddp)


class CartesianCircle(Reference):
    """Tool circle through damped least-squares IK, tabulated at ``h`` then interpolated."""

    def __init__(self, q0, model, radius, frequency, axis, h, duration):
        super().__init__(q0)
        self.h = h
        n_ticks = int(round(duration / h)) + 3
        ts = np.arange(n_ticks) * h
        start = model.tool_pose(self.q0).translation.copy()
        e_axis = {"x": 0, "y": 1, "z": 2}[axis]
        u, w = [np.eye(3)[i] for i in range(3) if i != e_axis]
        qs = np.empty((n_ticks, self.n))
        q = self.q0.copy()
        for k, t in enumerate(ts):
            # circle through the start point: centre at start − r·u, smooth start via (1 − cos)
            phase = 2 * np.pi * frequency * t
            target = start + radius * ((np.cos(phase) - 1.0) * u + np.sin(phase) * w)
            for _ in range(3):
                err = target - model.tool_pose(q).translation
                J = model.tool_jacobian(q)[:3]
                q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(3), err)
            qs[k] = q
        self._ts, self._q = ts, qs
        self._v = np.gradient(qs, h, axis=0)
        self._a = np.gradient(self._v, h, axis=0)
        self._v[0] = 0.0

    def _eval(self, t):
        k = np.clip(np.rint(t[:, 0] / self.h).astype(int), 0, len(self._ts) - 1)
        return self._q[k], self._v[k], self._a[k]


def read_waypoint_csv(path: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``t,q1..qn`` rows (s, rad) → times ``(N,)``, points ``(N, n)``."""
    rows = []
    try:
        with open(path, newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), 1):
                if not row or row[0].lstrip().startswith("#"):
                    continue
                if len(row) != n + 1:
                    raise ConfigError(f"{path}:{lineno}: expected {n + 1} columns (t, q1..q{n}), got {len(row)}")
                try:
                    rows.append([float(x) for x in row])
                except ValueError:
                    if not rows:
                        continue  # a header line
                    raise ConfigError(f"{path}:{lineno}: expected numbers, got {row}") from None
    except OSError as exc:
        raise ConfigError(f"reference.path: cannot read {path} ({exc.strerror})") from None
    if not rows:
        raise ConfigError(f"{path}: no waypoints")
    data = np.array(rows)
    return data[:, 0], data[:, 1:]


def make_reference(cfg: ReferenceConfig, q0: np.ndarray, *, model=None, h: float = 0.001,
                   duration: float | None = None, base_dir: Path | None = None) -> Reference:
    """Build the configured reference starting at ``q0`` (rad)."""
    p = cfg.params
    if cfg.kind == "hold":
        return Hold(q0)
    if cfg.kind == "sinusoid":
        return Sinusoid(q0, p["amplitude"], p["frequency"])
    if cfg.kind == "quintic":
        pts = np.array(p["waypoints"])
        times = p["segment_time"] * np.arange(1, len(pts) + 1)
        return TimedWaypoints(q0, times, pts)
    if cfg.kind == "csv":
        path = Path(p["path"])
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        times, pts = read_waypoint_csv(str(path), len(q0))
        return TimedWaypoints(q0, times, pts)
    if cfg.kind == "cartesian-circle":
        if model is None or duration is None:
            raise ConfigError("reference.kind: cartesian-circle needs a model and a duration")
        return CartesianCircle(q0, model, p["radius"], p["frequency"], p["axis"], h, duration)
    raise ConfigError(f"reference.kind: unknown kind {cfg.kind!r}")
