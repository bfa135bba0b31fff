"""Per-substep arithmetic of the realistic plant, compiled with numba.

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

from stoftsmc_base.jit import njit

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
