"""The simulated arm: the "true" robot the controller does not know exactly.

The true arm is the URDF with the configured per-link mass and inertia errors,
friction, an unknown payload at the tool from ``t0`` (Case II) and an abrupt
external wrench at the tool over an interval (Case III), both entering through
the tool Jacobian transpose; the measurement is encoder-quantized (counts per
revolution) with optional noise. :meth:`Plant.step` takes the torque setpoint
of one tick; with an actuation delay of d ticks it acts d ticks later (a
d-deep pipeline, filled at :meth:`reset` with the torque holding the arm).

``profile: ideal`` — rigid joints, the setpoint is the joint torque, viscous
and smooth (tanh) Coulomb friction at the joint. Two integrators, both with
zero-order-hold torque over a tick of length h:

``discrete``
    the paper's Euler model, eq. 5: ``q⁺ = q + h v``, ``v⁺ = v + h q̈(q, v, τ)``.
``continuous``
    ``substeps`` semi-implicit Euler steps of ``h / substeps`` each (velocity
    first, then position with the new velocity), one ``aba`` each.

``profile: realistic`` — two-mass joints (motor side ``θm`` with inertia, friction
with stiction and a Stribeck curve, the drive's current loop and torque ripple;
a spring and damper to the link ``q``), the drive's velocity estimate; see
:func:`.plant_kernels.flexible_tick`. ``substeps`` semi-implicit Euler steps per tick
(``continuous`` only). The rigid-body terms ``M⁻¹(q)`` and ``nle(q, v)`` are
evaluated once per tick, at its start, and held over the substeps: the arm moves
< 5 mrad per 1 ms tick, so they change by O(h) over it, the same order the
paper's eq. 5 neglects; what must be resolved inside the tick (the joint
resonance, 40–100 Hz with the defaults, the current loop and the friction
switch) is integrated per substep in one compiled call. Two pinocchio calls per
tick instead of ``substeps`` ``aba`` calls are what keeps the realistic plant
cheaper than the ideal one.

Deterministic: noise comes from ``numpy.random.default_rng(seed)`` drawn in
fixed blocks, so the same config and seed give bit-identical runs.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from stoftsmc_base.errors import ConfigError

from ..model import RobotModel
from . import plant_kernels as PK

if TYPE_CHECKING:
    from ..config import CaseConfig, Config
    from .plant_config import PlantConfig

GRAVITY = np.array([0.0, 0.0, -9.81])  # m/s², world frame (pinocchio's default)
FEEDBACK = ("dual", "link", "motor")     # what the drives measure (bus.cia402.feedback)


def feedback_of(cfg: Config) -> str:
    """The drives' feedback of a config: ``bus.cia402.feedback``, or ``dual`` without a CiA 402 bus."""
    bus = cfg.bus
    opts = getattr(bus, "cia402", None) if bus is not None else None
    return str(getattr(opts, "feedback", "dual"))
_NOISE_BLOCK = 4096                     # ticks of noise drawn at once


class Plant:
    """True arm state ``q`` (rad), ``v`` (rad/s) advanced by :meth:`step`."""

    def __init__(self, model: RobotModel, cfg: PlantConfig, h: float, case: CaseConfig | None = None,
                 seed: int = 0, integrator: str | None = None, feedback: str = "dual"):
        n = model.n
        if feedback not in FEEDBACK:
            raise ConfigError(f"bus.cia402.feedback: expected one of {', '.join(FEEDBACK)}, got {feedback!r}")
        self.feedback = feedback
        self.model, self.cfg, self.h, self.case = model, cfg, h, case
        self.n = n
        self.integrator = integrator or cfg.integrator
        self.realistic = cfg.profile == "realistic"
        if self.realistic and self.integrator == "discrete":
            raise ConfigError("plant.integrator: 'discrete' (eq. 5) is the rigid arm of profile: ideal; "
                              "the realistic profile integrates its joints with substeps (continuous)")
        self.substeps = 1 if self.integrator == "discrete" else cfg.substeps
        self.dt = h / self.substeps
        # viscous, Coulomb and this tick's load torque, rows of law_kernels.P_*
        self._params = np.zeros((3, n))
        self._params[PK.P_VISCOUS] = cfg.viscous
        self._params[PK.P_COULOMB] = cfg.coulomb
        self.inv_vs = 1.0 / cfg.coulomb_velocity
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.t = 0.0
        self.k = 0
        self.tau_ext = self._params[PK.P_TAU_EXT]   # N·m, joint torque of payload and external force this tick
        # a case without payload or force leaves tau_ext at 0: not recomputed per tick
        self._loaded = case is not None and (case.payload is not None or case.external_force is not None)
        self._tau_net = np.zeros(n)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros((_NOISE_BLOCK, 2, n))
        self._noise_i = _NOISE_BLOCK
        cpr = cfg.encoder_counts_per_rev
        self.resolution = 0.0 if cpr == 0 else 2.0 * np.pi / cpr   # rad per count; 0 = ideal
        self._qm = np.zeros(n)
        self._vm = np.zeros(n)
        #: rad, the motor encoder's angle (joint side, whole counts of motor_encoder_counts_per_rev),
        #: filled by :meth:`measure` (a dual-encoder drive's 0x60E4); the link's position when rigid
        self.motor_measured = np.zeros(n)
        self.delay = cfg.delay_ticks
        self._fifo = np.zeros((max(self.delay, 1), n))  # torques sent, not yet acting (N·m)
        self._head = 0
        self.tau_acting = np.zeros(n)     # N·m, the setpoint acting over the last step
        if self.realistic:
            self._init_realistic(cfg)

    def _init_realistic(self, cfg: PlantConfig) -> None:
        n, dt = self.n, self.dt
        r = np.zeros((PK.R_ROWS, n))
        r[PK.R_JM_INV] = 1.0 / cfg.motor_inertia
        r[PK.R_K] = cfg.joint_stiffness
        r[PK.R_C] = cfg.joint_damping
        r[PK.R_VISC] = cfg.viscous
        r[PK.R_FC] = cfg.coulomb
        r[PK.R_FS] = cfg.breakaway
        r[PK.R_VS_INV] = 1.0 / cfg.stribeck_velocity
        r[PK.R_A_CUR] = 1.0 - math.exp(-2.0 * math.pi * cfg.current_bandwidth_hz * dt)
        r[PK.R_A_VEL] = 1.0 - math.exp(-2.0 * math.pi * cfg.velocity_filter_hz * dt)
        link_velocity = self.feedback == "link"    # a drive with the output encoder only differences it
        r[PK.R_RES_M_INV] = (cfg.encoder_counts_per_rev if link_velocity else cfg.motor_encoder_counts_per_rev) / (
            2.0 * math.pi)
        r[PK.R_VEL_LINK] = 1.0 if link_velocity else 0.0
        self._res_motor = cfg.motor_encoder_counts_per_rev / (2.0 * math.pi)
        r[PK.R_RIPPLE] = cfg.torque_ripple
        r[PK.R_RIPPLE_P] = cfg.torque_ripple_periods
        self._r = r
        self._s = np.zeros((PK.S_ROWS, n))
        self._acc = np.zeros(n)
        self._filtered = cfg.velocity_estimate == "filtered"
        self._tick = PK.flexible_tick if cfg.elastic else PK.rigid_tick
        if not cfg.elastic:
            # rigid joints: the motor side moves with the link, its inertia adds to M's diagonal
            self.model.set_armature(cfg.motor_inertia, field="plant.motor_inertia")
        self._motor_side = self.feedback == "motor"

    @classmethod
    def from_config(cls, cfg: Config, case: str | None = None, integrator: str | None = None,
                    seed: int | None = None, feedback: str | None = None) -> Plant:
        """The config's plant; ``feedback`` overrides what its drives measure (default :func:`feedback_of`)."""
        model = RobotModel(cfg.robot.urdf, cfg.plant.mass_scale, cfg.plant.inertia_scale)
        case_cfg = cfg.cases[case] if case is not None else None
        return cls(model, cfg.plant, cfg.h, case_cfg, cfg.seed if seed is None else seed, integrator,
                   feedback_of(cfg) if feedback is None else feedback)

    def reset(self, q0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start at ``q0`` (rad), velocity ``v0`` (rad/s, default rest), held by its gravity torque.

        The pipeline of unapplied setpoints is filled with the true gravity torque at
        ``q0`` (the drive was holding the arm); the realistic joints start in static
        equilibrium (spring deflected by it, the motor at the link's velocity).
        """
        self.q[:] = q0
        self.v[:] = 0.0 if v0 is None else v0
        self.t = 0.0
        self.k = 0
        self._rng = np.random.default_rng(self._seed)
        self._noise_i = _NOISE_BLOCK
        self._head = 0
        if self.delay == 0 and not self.realistic:
            return
        hold = self.model.gravity(self.q)
        self._fifo[:] = hold
        self.tau_acting[:] = hold
        if self.realistic:
            s = self._s
            s[:] = 0.0
            s[PK.S_QM] = self.q + (hold / self._r[PK.R_K] if self.cfg.elastic else 0.0)
            s[PK.S_VM] = self.v
            s[PK.S_TAU_M] = hold
            angle = self.q if self.feedback == "link" else s[PK.S_QM]   # the velocity's encoder
            s[PK.S_QM_COUNTS] = np.floor(angle * self._r[PK.R_RES_M_INV])
            s[PK.S_V_FILT] = self.v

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
        """Advance one tick h; ``tau`` (N·m) is this tick's setpoint, acting after the delay (ZOH).

        With a delay of d ≥ 1 ticks this is :meth:`advance` then :meth:`latch` ``(tau)``: the
        tick's motion does not depend on its own setpoint, so a simulated drive can compute
        it before that setpoint arrives.
        """
        if self.delay:
            self.advance()
            self.latch(tau)
        else:
            self.tau_acting[:] = tau
            self._integrate(tau)

    def advance(self) -> None:
        """[delay ≥ 1] Advance one tick h under the setpoint latched d ticks ago; :meth:`latch` follows."""
        np.copyto(self.tau_acting, self._fifo[self._head])
        self._integrate(self.tau_acting)

    def latch(self, tau: np.ndarray) -> None:
        """[delay ≥ 1] ``tau`` (N·m) is the setpoint of the tick :meth:`advance` just ran; it acts d ticks on."""
        self._fifo[self._head] = tau
        self._head = (self._head + 1) % self.delay

    def _integrate(self, tau: np.ndarray) -> None:
        q, v, dt = self.q, self.v, self.dt
        # Loads change slowly against 1 ms (the arm moves < 5 mrad per tick): held per tick.
        if self._loaded:
            self.external_torque(q, self.t, self.tau_ext)
        model, data = self.model.model, self.model.data
        if self.realistic:
            minv = pin.computeMinverse(model, data, q)      # data.Minv
            nle = pin.nonLinearEffects(model, data, q, v)
            self._tick(q, v, self._s, self._r, tau, self.tau_ext, minv, nle, dt, self.substeps, self._acc)
        else:
            aba = pin.aba
            tau_net, p, inv_vs = self._tau_net, self._params, self.inv_vs
            semi_implicit = self.integrator != "discrete"
            PK.net_torque(tau, v, p, inv_vs, tau_net)
            for _ in range(self.substeps):
                PK.integrate_then_net_torque(q, v, aba(model, data, q, v, tau_net), dt, semi_implicit, tau, p,
                                            inv_vs, tau_net)
        self.k += 1
        self.t = self.k * self.h

    def clamp_joints(self, held: np.ndarray, q_hold: np.ndarray, qm_hold: np.ndarray) -> None:
        """Joints where ``held`` (bool, (n,)) stand still at ``q_hold`` (link) / ``qm_hold`` (motor side), rad.

        A closed holding brake (simulated drive): called after :meth:`step`, it puts the
        held joints back where their brake closed, at rest. The other joints were
        integrated with the held ones free for that step (an error of one step's motion).
        """
        np.copyto(self.q, q_hold, where=held)
        np.copyto(self.v, 0.0, where=held)
        if self.realistic:
            s = self._s
            np.copyto(s[PK.S_QM], qm_hold, where=held)
            np.copyto(s[PK.S_VM], 0.0, where=held)
            np.copyto(s[PK.S_V_FILT], 0.0, where=held)
            angle = q_hold if self.feedback == "link" else qm_hold
            counts = np.floor(angle * self._r[PK.R_RES_M_INV])      # the encoder stands still too
            np.copyto(s[PK.S_QM_COUNTS], counts, where=held)

    @property
    def motor_position(self) -> np.ndarray | None:
        """Realistic profile: the motor-side angle θm (rad, joint side); None for the rigid arm."""
        return self._s[PK.S_QM] if self.realistic else None

    # ----------------------------------------------------------------- sensing

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """What the drives report: position actual 0x6064 (rad, whole counts, plus noise) and
        velocity actual 0x606C (rad/s); the motor encoder's angle (0x60E4) in :attr:`motor_measured`.

        The one measurement model of ``sim`` and the simulated drive. ``profile: ideal``: the
        rigid link, position at ``encoder_counts_per_rev``, the true velocity. ``realistic``, by
        ``feedback`` (``bus.cia402.feedback``, :func:`feedback_of`):

        ``dual``
            position from the output (link) encoder at ``encoder_counts_per_rev``; velocity from
            the motor encoder through the gear; the motor angle at ``motor_encoder_counts_per_rev``.
        ``link``
            the output encoder alone: position and velocity (its difference) from the link.
        ``motor``
            the motor encoder alone: position at ``motor_encoder_counts_per_rev``, velocity from it.

        The velocity is the drive's low-passed encoder difference (``velocity_estimate:
        filtered``) or that encoder's true velocity (``ideal``); ``velocity_noise`` is added
        to either. Returns preallocated arrays, overwritten on the next call.
        """
        if self._noise_i == _NOISE_BLOCK:
            self._rng.standard_normal(out=self._noise)
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        q, v, resolution = self.q, self.v, self.resolution
        if self.realistic:
            s = self._s
            PK.whole_counts(s, self._res_motor, self.motor_measured)
            if self._motor_side:
                q, resolution = s[PK.S_QM], 1.0 / self._res_motor
            if self._filtered:
                v = s[PK.S_V_FILT]
            elif self.feedback != "link":
                v = s[PK.S_VM]              # the motor encoder's own velocity, through the gear
        else:
            np.copyto(self.motor_measured, self.q)
        PK.encoder(q, v, resolution, self.cfg.position_noise, self.cfg.velocity_noise,
                  noise, self._qm, self._vm)
        return self._qm, self._vm
