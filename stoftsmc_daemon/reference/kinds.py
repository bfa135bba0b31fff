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
    the tool traces a circle of ``radius`` (m) at ``frequency`` (Hz) through its
    start point, in the plane normal to world ``axis``, keeping its start
    orientation; joint references by damped least-squares inverse kinematics
    of the full pose (the paper's Case I used Jacobian-based IK), velocities
    and accelerations by differentiating them. Periodic: one period is
    tabulated and repeats for as long as the run lasts (a daemon without
    ``--duration`` runs past the case's duration).

The ``cases`` section's schema is here too (:class:`CaseConfig`): each case
names its reference by ``kind``. A relative CSV ``path`` is resolved against the
folder of the config file that is loaded (not the working directory, which is
``/`` under systemd).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import BeforeValidator, Discriminator, Tag, ValidationInfo, field_validator, model_validator

from stoftsmc_base.config_schema import TAG_PREFIX, Choice, NonEmptyStr, Number, Section, Vector, fail
from stoftsmc_base.errors import ConfigError

from . import sample_kernels as RK

CASES = ("I", "II", "III")


# --------------------------------------------------------------------------- schema


class HoldRef(Section):
    kind: Literal["hold"]


class SinusoidRef(Section):
    kind: Literal["sinusoid"]
    amplitude: Vector()            # rad
    frequency: Vector(0)           # Hz


class QuinticRef(Section):
    kind: Literal["quintic"]
    waypoints: list[Vector()]      # rad, one joint position per segment end
    segment_time: Number(0, lo_open=True)   # s

    @field_validator("waypoints")
    @classmethod
    def _some(cls, v):
        if not v:
            raise fail("expected a list of joint positions")
        return v


class CsvRef(Section):
    kind: Literal["csv"]
    path: NonEmptyStr              # t,q1..q6 rows; relative to the config file's folder

    @field_validator("path")
    @classmethod
    def _resolve(cls, v: str, info: ValidationInfo) -> str:
        base = (info.context or {}).get("base_dir")
        return str(Path(base) / v) if base is not None and not Path(v).is_absolute() else v


class CircleRef(Section):
    kind: Literal["cartesian-circle"]
    radius: Number(0, lo_open=True)      # m
    frequency: Number(0, lo_open=True)   # Hz
    axis: Choice("x", "y", "z") = "x"    # world axis normal to the circle's plane


_KINDS = {"hold": HoldRef, "sinusoid": SinusoidRef, "quintic": QuinticRef, "csv": CsvRef, "cartesian-circle": CircleRef}
REFERENCE_KINDS = tuple(_KINDS)


def _kind(v) -> str | None:
    k = v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None)
    return None if k is None else TAG_PREFIX + str(k)


ReferenceConfig = Annotated[Union[tuple(Annotated[c, Tag(TAG_PREFIX + k)] for k, c in _KINDS.items())],
                            Discriminator(_kind)]


class PayloadConfig(Section):
    mass: Number(0, lo_open=True)        # kg
    com: Vector(n=3) = [0.0, 0.0, 0.0]   # m, in the tool frame
    t0: Number(0)                        # s


class ExternalForceConfig(Section):
    force: Vector(n=3)                   # N, world frame, at the tool
    torque: Vector(n=3) = [0.0, 0.0, 0.0]   # N·m, world frame
    start: Number(0)                     # s
    end: Number(0)                       # s

    @model_validator(mode="after")
    def _after_start(self):
        if self.end <= self.start:
            raise fail(f"expected after start ({self.start:g} s), got {self.end:g}", key="end")
        return self


class CaseConfig(Section):
    duration: Number(0, lo_open=True)    # s
    reference: ReferenceConfig
    payload: PayloadConfig | None = None
    external_force: ExternalForceConfig | None = None


def _case_names(v):
    if isinstance(v, dict):
        for name in v:
            if name not in CASES:
                raise fail(f"unknown case (expected {', '.join(CASES)})", key=str(name))
    return v


Cases = Annotated[dict[str, CaseConfig], BeforeValidator(_case_names)]


# --------------------------------------------------------------------------- references


class Reference:
    """A joint-space reference; a subclass supplies :meth:`_row`, one time into three ``(n,)`` rows.

    :meth:`sample` (the daemon, once per tick) and :meth:`table` (offline, a whole
    run) call the same compiled scalar kernel, so both give the same bits; a
    sample allocates nothing (the kernels are numba loops over the joints).
    """

    def __init__(self, q0: np.ndarray):
        self.q0 = np.array(q0, dtype=np.float64)
        self.n = len(self.q0)

    def _row(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        raise NotImplementedError

    def table(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """References at every time in ``times`` (s), each ``(N, n)``."""
        ts = np.asarray(times, dtype=np.float64).reshape(-1)
        out = tuple(np.empty((len(ts), self.n)) for _ in range(3))
        for k, t in enumerate(ts):
            self._row(float(t), out[0][k], out[1][k], out[2][k])
        return out

    def sample(self, t: float, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """[RT] References at ``t`` (s) written into ``q``, ``v``, ``a`` (each ``(n,)``)."""
        self._row(t, q, v, a)


class Hold(Reference):
    def _row(self, t, q, v, a):
        RK.hold(self.q0, q, v, a)


class Sinusoid(Reference):
    def __init__(self, q0, amplitude, frequency):
        super().__init__(q0)
        self.A = np.broadcast_to(np.asarray(amplitude, dtype=np.float64), self.q0.shape).copy()
        self.w = np.broadcast_to(2.0 * np.pi * np.asarray(frequency, dtype=np.float64), self.q0.shape).copy()

    def _row(self, t, q, v, a):
        RK.sinusoid(t, self.q0, self.A, self.w, q, v, a)


class TimedWaypoints(Reference):
    """Rest-to-rest quintics ``p(τ) = 10τ³ − 15τ⁴ + 6τ⁵`` between timed joint waypoints."""

    def __init__(self, q0, times, points):
        super().__init__(q0)
        self.times = np.concatenate([[0.0], np.asarray(times, dtype=np.float64)])
        self.points = np.ascontiguousarray(np.vstack([self.q0, np.asarray(points, dtype=np.float64)]))
        if np.any(np.diff(self.times) <= 0):
            raise ConfigError("reference: waypoint times must increase strictly (and start after 0)")

    def _row(self, t, q, v, a):
        RK.quintic_waypoints(t, self.times, self.points, q, v, a)


class CartesianCircle(Reference):
    """Tool circle by damped least-squares IK of the pose, one period tabulated at ``h``, repeated.

    The IK holds the start orientation too, so the 6×6 problem has one solution
    near the previous one and the joint path closes after a period: the table
    wraps without a jump, and ``v``, ``a`` are periodic central differences.
    """

    def __init__(self, q0, model, radius, frequency, axis, h):
        super().__init__(q0)
        self.h = h
        n_ticks = max(3, int(round(1.0 / (frequency * h))))   # one period
        period = n_ticks * h
        pose = model.tool_pose(self.q0)
        start, r0 = pose.translation.copy(), pose.rotation.copy()
        e_axis = {"x": 0, "y": 1, "z": 2}[axis]
        u, w = [np.eye(3)[i] for i in range(3) if i != e_axis]
        qs = np.empty((n_ticks, self.n))
        q = self.q0.copy()
        err = np.empty(6)
        for k in range(n_ticks + 1):   # one extra period step so the wrap starts from a converged q
            phase = 2 * np.pi * (k % n_ticks) * h / period
            # circle through the start point: centre at start − r·u
            target = start + radius * ((np.cos(phase) - 1.0) * u + np.sin(phase) * w)
            for _ in range(3):
                p = model.tool_pose(q)
                err[:3] = target - p.translation
                re = r0 @ p.rotation.T          # rotation still to go, world frame
                err[3:] = 0.5 * np.array([re[2, 1] - re[1, 2], re[0, 2] - re[2, 0], re[1, 0] - re[0, 1]])
                J = model.tool_jacobian(q)
                q = q + J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(6), err)
            qs[k % n_ticks] = q
        self._q = qs
        self._v = (np.roll(qs, -1, axis=0) - np.roll(qs, 1, axis=0)) / (2 * h)
        self._a = (np.roll(qs, -1, axis=0) - 2 * qs + np.roll(qs, 1, axis=0)) / h**2

    def _row(self, t, q, v, a):
        RK.periodic_table(t, self.h, self._q, self._v, self._a, q, v, a)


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


def make_reference(cfg, q0: np.ndarray, *, model=None, h: float = 0.001,
                   duration: float | None = None) -> Reference:
    """Build the configured reference (a :data:`ReferenceConfig`) starting at ``q0`` (rad).

    ``duration`` is accepted for callers' symmetry; no reference depends on it.
    """
    if cfg.kind == "hold":
        return Hold(q0)
    if cfg.kind == "sinusoid":
        return Sinusoid(q0, cfg.amplitude, cfg.frequency)
    if cfg.kind == "quintic":
        pts = np.array(cfg.waypoints)
        times = cfg.segment_time * np.arange(1, len(pts) + 1)
        return TimedWaypoints(q0, times, pts)
    if cfg.kind == "csv":
        times, pts = read_waypoint_csv(cfg.path, len(q0))
        return TimedWaypoints(q0, times, pts)
    if cfg.kind == "cartesian-circle":
        if model is None:
            raise ConfigError("reference.kind: cartesian-circle needs a robot model")
        return CartesianCircle(q0, model, cfg.radius, cfg.frequency, cfg.axis, h)
    raise ConfigError(f"reference.kind: unknown kind {cfg.kind!r}")
