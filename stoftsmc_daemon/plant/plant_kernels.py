"""Per-substep arithmetic of the simulated arm, compiled with numba (realistic and rigid plants).

One call advances a whole tick (all substeps), so the Python binding is crossed
a fixed number of times per tick whatever the substep count: the rigid-body
terms ``M⁻¹`` and ``nle`` come in once per tick (see :mod:`.core` for why that
is accurate enough), the joint, drive and friction effects are integrated here.

State is one ``(S_ROWS, n)`` buffer, parameters one ``(R_ROWS, n)`` buffer;
rows are named below. ``NUMBA_DISABLE_JIT=1`` runs the same code as Python.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from stoftsmc_base.jit import njit

Buf = npt.NDArray[np.float64]   # a float64 vector, or a (rows, n) buffer

# rows of the realistic plant's state buffer
S_QM, S_VM, S_TAU_M, S_QM_COUNTS, S_V_FILT, S_TAU_S = range(6)
S_ROWS = 6
# rows of its parameter buffer
# R_RES_M_INV: counts per rad of the encoder the drive's velocity is differenced from (the motor
# encoder through the gear; the link encoder for feedback "link"); R_VEL_LINK: 1 where that encoder
# is on the link side, 0 on the motor side
(R_JM_INV, R_K, R_C, R_VISC, R_FC, R_FS, R_VS_INV, R_A_CUR, R_A_VEL, R_RES_M_INV, R_RIPPLE,
 R_RIPPLE_P, R_VEL_LINK) = range(13)
R_ROWS = 13


@njit(cache=True)
def _minv(minv, i, j):
    """``M⁻¹[i, j]`` from pinocchio's upper triangle."""
    return minv[i, j] if i <= j else minv[j, i]


@njit(cache=True)
def _drive_torque(s, r, i, tau_in, angle):
    """Current loop (first order, exact step) ``τm += a (τin − τm)``, then ripple ``τm (1 + r sin(P θ))``."""
    tm = s[S_TAU_M, i] + r[R_A_CUR, i] * (tau_in - s[S_TAU_M, i])
    s[S_TAU_M, i] = tm
    if r[R_RIPPLE, i] != 0.0:
        tm *= 1.0 + r[R_RIPPLE, i] * math.sin(r[R_RIPPLE_P, i] * angle)
    return tm


@njit(cache=True)
def _friction(r, i, v, vfree, w):
    """Velocity after Coulomb–Stribeck friction taken implicitly over a step.

    ``w`` is dt / inertia. The level ``Fc + (Fs − Fc) exp(−(v/vs)²)`` is taken at the
    step's start velocity ``v``; if the impulse that would stop the joint from its free
    velocity ``vfree`` is within it, the joint sticks (exact stiction, no chatter at any
    step size), else the level is subtracted against the motion.
    """
    x = v * r[R_VS_INV, i]
    level = r[R_FC, i] + (r[R_FS, i] - r[R_FC, i]) * math.exp(-x * x)
    if abs(vfree) <= w * level:
        return 0.0
    return vfree - w * level if vfree > 0.0 else vfree + w * level


@njit(cache=True)
def _drive_velocity(s, r, i, angle, dt):
    """The drive's velocity: the motor angle in whole counts, differenced over dt, low-passed."""
    counts = math.floor(angle * r[R_RES_M_INV, i])
    vd = (counts - s[S_QM_COUNTS, i]) / (r[R_RES_M_INV, i] * dt)
    s[S_QM_COUNTS, i] = counts
    s[S_V_FILT, i] += r[R_A_VEL, i] * (vd - s[S_V_FILT, i])


@njit(cache=True)
def flexible_tick(q, v, s, r, tau_in, tau_ext, minv, nle, dt, substeps, acc):
    """Advance the two-mass joints one tick of ``substeps × dt`` with setpoint ``tau_in`` held.

    Per joint i (joint side, through the gear), semi-implicit Euler per substep:
    drive torque ``τa`` (:func:`_drive_torque`); spring ``τs = k (θm − q) + c (θ̇m − q̇)``;
    motor ``Jm θ̈m = τa − τs − b θ̇m − F(θ̇m)`` with friction :func:`_friction`;
    link ``q̈ = M⁻¹(τs + τext − nle)`` with ``M⁻¹``, ``nle`` of the tick's start;
    the drive's velocity from the motor angle, or the link's with ``R_VEL_LINK`` (:func:`_drive_velocity`).
    """
    n = q.shape[0]
    for _ in range(substeps):
        for i in range(n):
            s[S_TAU_S, i] = r[R_K, i] * (s[S_QM, i] - q[i]) + r[R_C, i] * (s[S_VM, i] - v[i])
        for i in range(n):
            acc[i] = 0.0
            for j in range(n):
                acc[i] += _minv(minv, i, j) * (s[S_TAU_S, j] + tau_ext[j] - nle[j])
        for i in range(n):
            tm = _drive_torque(s, r, i, tau_in[i], s[S_QM, i])
            vm = s[S_VM, i]
            w = dt * r[R_JM_INV, i]
            vm = _friction(r, i, vm, vm + w * (tm - s[S_TAU_S, i] - r[R_VISC, i] * vm), w)
            s[S_VM, i] = vm
            s[S_QM, i] += dt * vm
            v[i] += dt * acc[i]
            q[i] += dt * v[i]
            _drive_velocity(s, r, i, q[i] if r[R_VEL_LINK, i] != 0.0 else s[S_QM, i], dt)


@njit(cache=True)
def rigid_tick(q, v, s, r, tau_in, tau_ext, minv, nle, dt, substeps, acc):
    """Advance rigid joints (motor inertia in ``M`` as armature) one tick; see :func:`flexible_tick`.

    ``q̈* = M⁻¹(τa + τext − nle − b q̇)``, ``q̇* = q̇ + dt q̈*``, then friction per joint
    with ``w = dt M⁻¹[i, i]`` (the joint's own inertia; the friction impulse's coupling
    to the other joints is neglected), ``q += dt q̇``.
    """
    n = q.shape[0]
    for _ in range(substeps):
        for i in range(n):
            s[S_TAU_S, i] = _drive_torque(s, r, i, tau_in[i], q[i]) + tau_ext[i] - nle[i] - r[R_VISC, i] * v[i]
        for i in range(n):
            acc[i] = 0.0
            for j in range(n):
                acc[i] += _minv(minv, i, j) * s[S_TAU_S, j]
        for i in range(n):
            v[i] = _friction(r, i, v[i], v[i] + dt * acc[i], dt * minv[i, i])
            q[i] += dt * v[i]
            s[S_QM, i] = q[i]
            s[S_VM, i] = v[i]
            _drive_velocity(s, r, i, q[i], dt)


@njit(cache=True)
def whole_counts(s, counts_per_rad, out):
    """The motor encoder's angle ``θm`` in whole counts (rad): ``floor(θm · counts_per_rad) / counts_per_rad``."""
    for i in range(out.shape[0]):
        out[i] = np.floor(s[S_QM, i] * counts_per_rad) / counts_per_rad   # a float: NaN stays NaN


# ----------------------------------------------------------------------------- the rigid plant
# (moved from the control core: the plant owns what it means)


# rows of the plant parameter buffer
P_VISCOUS, P_COULOMB, P_TAU_EXT = range(3)


@njit(cache=True)
def net_torque(tau: Buf, v: Buf, p: Buf, inv_vs: float, out: Buf) -> None:
    """``τ + τ_ext − (b v + Fc tanh(v / v_s))``: applied torque minus smooth friction (N·m)."""
    for i in range(tau.shape[0]):
        out[i] = tau[i] + p[P_TAU_EXT, i] - (p[P_VISCOUS, i] * v[i] + p[P_COULOMB, i] * math.tanh(v[i] * inv_vs))


@njit(cache=True)
def integrate_then_net_torque(q: Buf, v: Buf, a: Buf, dt: float, semi_implicit: bool, tau: Buf, p: Buf,
                              inv_vs: float, out: Buf) -> None:
    """One substep of ``dt`` with acceleration ``a``, then the next substep's net torque.

    ``semi_implicit``: ``v ← v + dt a`` then ``q ← q + dt v`` (new velocity);
    otherwise eq. 5's explicit Euler, ``q ← q + dt v`` with the old velocity.
    Fused into one call because the call, not the arithmetic, is the cost.
    """
    for i in range(q.shape[0]):
        if semi_implicit:
            v[i] += dt * a[i]
            q[i] += dt * v[i]
        else:
            q[i] += dt * v[i]
            v[i] += dt * a[i]
    net_torque(tau, v, p, inv_vs, out)


@njit(cache=True)
def encoder(q: Buf, v: Buf, resolution: float, position_noise: float, velocity_noise: float, noise: Buf,
            qm: Buf, vm: Buf) -> None:
    """Measured position (whole counts of ``resolution`` rad, plus noise) and drive velocity."""
    for i in range(q.shape[0]):
        x = q[i]
        if resolution > 0.0:
            x = math.floor(x / resolution) * resolution  # an absolute encoder reports whole counts
        qm[i] = x + position_noise * noise[0, i]
        vm[i] = v[i] + velocity_noise * noise[1, i]
