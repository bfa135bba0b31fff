"""The simulated arm: the "true" robot the controller does not know exactly.

The true arm is the URDF with the configured per-link mass and inertia errors,
per-joint viscous and smooth Coulomb friction, an unknown payload at the tool
from ``t0`` (Case II) and an abrupt external wrench at the tool over an
interval (Case III), both entering through the tool Jacobian transpose; the
measurement is encoder-quantized (counts per revolution) with optional noise.

Two integrators, both with zero-order-hold torque over a tick of length h:

``discrete``
    the paper's Euler model, eq. 5: ``q⁺ = q + h v``, ``v⁺ = v + h q̈(q, v, τ)``.
``continuous``
    ``substeps`` semi-implicit Euler steps of ``h / substeps`` each (velocity
    first, then position with the new velocity): stable for the friction here
    at 10 substeps per 1 ms tick (see tests/test_plant.py).

Deterministic: noise comes from ``numpy.random.default_rng(seed)`` drawn in
fixed blocks, so the same config and seed give bit-identical runs.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from typing import TYPE_CHECKING

from .control import kernels as K
from .model import RobotModel
from .schema import Choice, Number, Section, Vector

if TYPE_CHECKING:
    from .config import Config
    from .reference import CaseConfig


class PlantConfig(Section):
    """The ``plant`` section: the simulated "true" arm (the controller never sees these)."""

    integrator: Choice("continuous", "discrete") = "continuous"
    substeps: Number(1, integer=True) = 10
    mass_scale: Vector(0, lo_open=True) = 1.0      # per link, true / model
    inertia_scale: Vector(0, lo_open=True) = 1.0   # per link, rotational inertia true / model
    viscous: Vector(0) = 0.0                        # N·m·s/rad
    coulomb: Vector(0) = 0.0                        # N·m
    coulomb_velocity: Number(0, lo_open=True) = 0.01   # rad/s, tanh smoothing width
    encoder_counts_per_rev: Number(0, integer=True) = 2**19
    position_noise: Number(0) = 0.0                 # rad, std
    velocity_noise: Number(0) = 0.0                 # rad/s, std of the drive's velocity-actual

GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s², world frame (pinocchio's default)
_NOISE_BLOCK = 4096                     # ticks of noise drawn at once


class Plant:
    """True arm state ``q`` (rad), ``v`` (rad/s) advanced by :meth:`step`."""

    def __init__(self, model: RobotModel, cfg: PlantConfig, h: float, case: CaseConfig | None = None,
                 seed: int = 0, integrator: str | None = None):
        n = model.n
        self.model, self.cfg, self.h, self.case = model, cfg, h, case
        self.n = n
        self.integrator = integrator or cfg.integrator
        self.substeps = 1 if self.integrator == "discrete" else cfg.substeps
        self.dt = h / self.substeps
        # viscous, Coulomb and this tick's load torque, rows of kernels.P_*
        self._params = np.zeros((3, n))
        self._params[K.P_VISCOUS] = cfg.viscous
        self._params[K.P_COULOMB] = cfg.coulomb
        self.inv_vs = 1.0 / cfg.coulomb_velocity
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.t = 0.0
        self.k = 0
        self.tau_ext = self._params[K.P_TAU_EXT]   # N·m, joint torque of payload and external force this tick
        self._tau_net = np.zeros(n)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros((_NOISE_BLOCK, 2, n))
        self._noise_i = _NOISE_BLOCK
        cpr = cfg.encoder_counts_per_rev
        self.resolution = 0.0 if cpr == 0 else 2.0 * np.pi / cpr   # rad per count; 0 = ideal
        self._qm = np.zeros(n)
        self._vm = np.zeros(n)

    @classmethod
    def from_config(cls, cfg: Config, case: str | None = None, integrator: str | None = None,
                    seed: int | None = None) -> "Plant":
        model = RobotModel(cfg.robot.urdf, cfg.plant.mass_scale, cfg.plant.inertia_scale)
        case_cfg = cfg.cases[case] if case is not None else None
        return cls(model, cfg.plant, cfg.h, case_cfg, cfg.seed if seed is None else seed, integrator)

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> None:
        self.q[:] = q0
        self.v[:] = 0.0 if v0 is None else v0
        self.t = 0.0
        self.k = 0
        self._rng = np.random.default_rng(self._seed)
        self._noise_i = _NOISE_BLOCK

    # ----------------------------------------------------------------- loads

    def external_torque(self, q: np.ndarray, t: float, out: np.ndarray) -> np.ndarray:
        """Joint torque (N·m) of the case's payload and external wrench at ``(q, t)``, ``Jᵀ w``."""
        out[:] = 0.0
        case = self.case
        if case is None:
            return out
        payload = case.payload if case.payload is not None and t >= case.payload.t0 else None
        force = case.external_force
        force = force if force is not None and force.start <= t < force.end else None
        if payload is None and force is None:
            return out
        wrench = np.zeros(6)  # [force; torque] at the tool origin, world-aligned axes
        if payload is not None:
            f = payload.mass * GRAVITY
            r = self.model.tool_pose(q).rotation @ payload.com
            wrench[:3] += f
            wrench[3:] += np.cross(r, f)
        if force is not None:
            wrench[:3] += force.force
            wrench[3:] += force.torque
        np.dot(self.model.tool_jacobian(q).T, wrench, out=out)
        return out

    # ----------------------------------------------------------------- dynamics

    def step(self, tau: np.ndarray) -> None:
        """Advance one tick h with joint torque ``tau`` (N·m) held constant (ZOH)."""
        q, v, dt = self.q, self.v, self.dt
        # Loads change slowly against 1 ms (the arm moves < 5 mrad per tick): held per tick.
        self.external_torque(q, self.t, self.tau_ext)
        aba, model, data = pin.aba, self.model.model, self.model.data
        tau_net, p, inv_vs = self._tau_net, self._params, self.inv_vs
        semi_implicit = self.integrator != "discrete"
        K.net_torque(tau, v, p, inv_vs, tau_net)
        for _ in range(self.substeps):
            K.integrate_then_net_torque(q, v, aba(model, data, q, v, tau_net), dt, semi_implicit, tau, p, inv_vs, tau_net)
        self.k += 1
        self.t = self.k * self.h

    # ----------------------------------------------------------------- sensing

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder position (rad, quantized to whole counts, plus noise) and drive velocity (rad/s).

        Returns preallocated arrays, overwritten on the next call.
        """
        if self._noise_i == _NOISE_BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        K.encoder(self.q, self.v, self.resolution, self.cfg.position_noise, self.cfg.velocity_noise,
                  noise, self._qm, self._vm)
        return self._qm, self._vm
