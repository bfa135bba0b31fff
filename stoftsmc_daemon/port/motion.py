"""Motions of the command port: immutable piecewise polynomials, built outside the loop, sampled per tick.

A :class:`Motion` is fully built (arrays allocated, checked) before it is handed to the loop
(:mod:`.handover`); the loop only calls :meth:`Motion.sample`, one compiled call that
allocates nothing. ``k_start`` is the tick whose time is the motion's t = 0: the planner
chose it and computed the start state as the previous motion's state at that tick, so a
replacement is continuous in position, velocity and acceleration.

Builders: :func:`from_ruckig` (ruckig's constant-jerk phases, brake pre-phase included),
:func:`hermite` (quintic segments between timed waypoints with given v and a; with v = a = 0
they are the rest-to-rest quintics ``10τ³ − 15τ⁴ + 6τ⁵`` of ``--trajectory``), :func:`constant`
(a hold) and :func:`splice` (one motion until a time, then another).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import pieces_kernels as PK

DEGREE = 5


@dataclass(frozen=True)
class Motion:
    """brk (n, P) piece starts (s, +inf = unused), coef (n, P, 6); duration: s until it holds (or coasts)."""

    brk: np.ndarray
    coef: np.ndarray
    duration: float
    kind: str = "hold"
    motion_id: int = 0
    k_start: int = 0
    h: float = 0.001
    info: dict = field(default_factory=dict)

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """[RT] State at ``t`` s from this motion's start, written into q, v, a."""
        PK.evaluate(t, self.brk, self.coef, q, v, a)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[non-RT] (q, v, a) at ``t`` s from the start, new arrays."""
        n = self.brk.shape[0]
        q, v, a = np.zeros(n), np.zeros(n), np.zeros(n)
        PK.evaluate(float(t), self.brk, self.coef, q, v, a)
        return q, v, a

    def jerk(self, t: float, j: int) -> float:
        """[non-RT] Joint ``j``'s jerk at ``t`` s from the start."""
        p = max(0, int(np.searchsorted(self.brk[j], t, side="right")) - 1)
        x, c = t - self.brk[j, p], self.coef[j, p]
        return float(6.0 * c[3] + x * (24.0 * c[4] + x * 60.0 * c[5]))

    def at_tick(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[non-RT] The state the loop samples at tick ``k`` (the same float time it computes)."""
        return self.state(k * self.h - self.k_start * self.h)

    def started(self, motion_id: int, k_start: int, h: float) -> Motion:
        return Motion(self.brk, self.coef, self.duration, self.kind, motion_id, k_start, h, self.info)

    def done_at(self) -> int:
        """The first tick at which this motion has reached its end (holds or coasts)."""
        return self.k_start + int(np.ceil(self.duration / self.h - 1e-9))


def _pack(pieces: list[list[tuple[float, list[float]]]]) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, a list of (start, coefficients) → padded (brk, coef) arrays."""
    n = len(pieces)
    p_max = max(len(p) for p in pieces)
    brk = np.full((n, p_max), np.inf)
    coef = np.zeros((n, p_max, DEGREE + 1))
    for j, plist in enumerate(pieces):
        for p, (t0, c) in enumerate(plist):
            brk[j, p] = t0
            coef[j, p, :len(c)] = c
    brk[:, 0] = 0.0
    return np.ascontiguousarray(brk), np.ascontiguousarray(coef)


def _unpack(m: Motion) -> list[list[tuple[float, list[float]]]]:
    out = []
    for j in range(m.brk.shape[0]):
        out.append([(float(m.brk[j, p]), m.coef[j, p].tolist()) for p in range(m.brk.shape[1])
                    if np.isfinite(m.brk[j, p])])
    return out


def constant(q: np.ndarray, kind: str = "hold") -> Motion:
    """Hold ``q`` at rest."""
    brk, coef = _pack([[(0.0, [float(x)])] for x in q])
    return Motion(brk, coef, 0.0, kind)


def _cubic(p: float, v: float, a: float, j: float) -> list[float]:
    return [p, v, a / 2.0, j / 6.0]


def from_ruckig(traj, kind: str) -> Motion:
    """A ruckig ``Trajectory`` (one section) as pieces; after its end the final state holds at rest
    (a zero final velocity) or, for a non-zero one, moves on at it (callers splice a stop there)."""
    pieces = []
    for prof in traj.profiles[0]:
        if prof.accel.duration > 0.0:       # a post-phase appears only for targets outside the limits
            raise ValueError("ruckig planned an acceleration post-phase (target outside the limits)")
        plist: list[tuple[float, list[float]]] = []
        t = 0.0
        b = prof.brake
        if b.duration > 0.0:
            for i in range(2):
                if b.t[i] > 0.0:
                    plist.append((t, _cubic(b.p[i], b.v[i], b.a[i], b.j[i])))
                    t += b.t[i]
        for i in range(7):
            if prof.t[i] > 0.0:
                plist.append((t, _cubic(prof.p[i], prof.v[i], prof.a[i], prof.j[i])))
                t += prof.t[i]
        v_end = prof.v[7] if abs(prof.v[7]) > 1e-12 else 0.0    # ruckig's rest is within rounding of 0
        plist.append((t, [prof.p[7], v_end]))       # the end: at rest, or on at the final velocity
        pieces.append(plist)
    brk, coef = _pack(pieces)
    return Motion(brk, coef, float(traj.duration), kind)


def hermite(times: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray, kind: str = "follow") -> Motion:
    """Quintics through ``(times[i], q[i], v[i], a[i])`` (times (m,) from 0, increasing; q, v, a (m, n)),
    holding the last point (its v and a should be 0) after ``times[-1]``."""
    m, n = q.shape
    pieces: list[list[tuple[float, list[float]]]] = [[] for _ in range(n)]
    for i in range(m - 1):
        T = float(times[i + 1] - times[i])
        for j in range(n):
            p0, v0, a0 = q[i, j], v[i, j], a[i, j]
            p1, v1, a1 = q[i + 1, j], v[i + 1, j], a[i + 1, j]
            d = p1 - p0
            c3 = (20.0 * d - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T * T) / (2.0 * T ** 3)
            c4 = (-30.0 * d + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T * T) / (2.0 * T ** 4)
            c5 = (12.0 * d - 6.0 * (v1 + v0) * T - (a0 - a1) * T * T) / (2.0 * T ** 5)
            pieces[j].append((float(times[i]), [p0, v0, a0 / 2.0, c3, c4, c5]))
    for j in range(n):
        pieces[j].append((float(times[-1]), [q[-1, j], v[-1, j], a[-1, j] / 2.0]))
    brk, coef = _pack(pieces)
    return Motion(brk, coef, float(times[-1]), kind)


def splice(first: Motion, t_cut: float, then: Motion, kind: str | None = None) -> Motion:
    """``first`` until ``t_cut`` s, then ``then`` (which must start from first's state at t_cut)."""
    a, b = _unpack(first), _unpack(then)
    pieces = []
    for pa, pb in zip(a, b):
        keep = [(t0, c) for t0, c in pa if t0 < t_cut] or [pa[0]]
        pieces.append(keep + [(t_cut + t0, c) for t0, c in pb])
    brk, coef = _pack(pieces)
    return Motion(brk, coef, t_cut + then.duration, kind or first.kind)


def violation(m: Motion, t_end: float, dt: float, lower, upper, vmax, amax, jmax) -> tuple[int, int, float]:
    """(kind, joint, t) of :func:`~.pieces_kernels.first_violation` over [0, t_end]."""
    kind, j, t = PK.first_violation(m.brk, m.coef, float(t_end), float(dt), lower, upper, vmax, amax, jmax)
    return int(kind), int(j), float(t)
