"""The simulated drives' per-SYNC arithmetic as compiled loops over the drives.

What :class:`~stoftsmc_drivers.simnode.SimNode` computes one drive at a time in Python
(``apply_sync``, ``joint_torque``, ``tpdo_frames``), for all drives in one call each, to
the same bits: RPDO1 payloads (0x6040 controlword u16, 0x6071 target torque i16 ‰)
into setpoints, setpoints into joint torque, sampled positions and velocities into
TPDO1 payloads (0x6064 i32 counts, 0x606C i32 counts/s, little-endian) and TPDO3 payloads
(0x60E4:01 i32 motor encoder counts). Rounding is
half to even, as Python's ``round``; the operations are in :mod:`.units`' order, so
the float results are identical. ``NUMBA_DISABLE_JIT=1`` runs the same code as Python.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from stoftsmc_base.jit import njit

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]
B = npt.NDArray[np.bool_]

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
CW_ENABLE_MASK, CW_ENABLE = 0x8F, 0x0F     # controlword "enable operation" (bit 7, fault reset, clear)
# Of the controlwords, only "shutdown" moves a drive out of Switch on disabled (CiA 402 Table 28)
CW_SHUTDOWN_MASK, CW_SHUTDOWN = 0x87, 0x06

# Per-drive state in two matrices, one row per quantity, so a kernel call checks few arguments
# (a compiled call costs about 0.1 us per array argument on top of its own work).
# int64 rows:
(I_PRESENT, I_CW, I_TARGET, I_MAX_TORQUE, I_RATED, I_DIRECTION, I_TORQUE_ACTUAL, I_OFFSET, I_POS, I_VEL,
 I_POS_M, I_ENABLED) = range(12)
I_ROWS = 12
# I_ENABLED: 1 Operation Enabled, 0 Switch on disabled (power off, brake closed: torque 0)
# float64 rows:
F_TORQUE_CONSTANT, F_CURRENT_LIMIT, F_JOINT_PER_MOTOR, F_RAD_PER_COUNT, F_TAU, F_RAD_PER_MOTOR_COUNT = range(6)
F_ROWS = 6


@njit(cache=True)
def keeps_state(cw: int | np.int64, enabled: int | np.int64) -> bool:
    """Controlword ``cw`` leaves a drive in Operation Enabled (``enabled``) or Switch on disabled."""
    if enabled:
        return bool((cw & CW_ENABLE_MASK) == CW_ENABLE)
    return bool((cw & CW_SHUTDOWN_MASK) != CW_SHUTDOWN)


@njit(cache=True)
def apply_rpdo1(raw: U8, ints: I64, flts: F64) -> bool:
    """``raw``: 4 bytes per drive (RPDO1: 0x6040 controlword, 0x6071 target ‰; those without
    ``I_PRESENT`` skipped) -> ``I_CW``, ``I_TARGET``; then every drive's joint torque.

    Torque (Operation Enabled): target ‰ (clamped to 0x6072) -> current (clamped) -> joint N·m
    (``F_TAU``), 0x6077 ‰ (``I_TORQUE_ACTUAL``); a drive in Switch on disabled (``I_ENABLED`` 0)
    applies none. False, with nothing written, when a present controlword does not keep its
    drive in its state (Operation Enabled: enable operation, no fault-reset edge; Switch on
    disabled: anything but shutdown): the SYNC makes a 402 transition.
    """
    n = ints.shape[1]
    i = 0
    for j in range(n):                       # every controlword checked before anything is written
        if not ints[I_PRESENT, j]:
            continue
        w = np.int64(raw[i]) | (np.int64(raw[i + 1]) << 8)
        if not keeps_state(w, ints[I_ENABLED, j]):
            return False
        i += 4
    i = 0
    for j in range(n):
        if not ints[I_PRESENT, j]:
            continue
        w = np.int64(raw[i]) | (np.int64(raw[i + 1]) << 8)
        t = np.int64(raw[i + 2]) | (np.int64(raw[i + 3]) << 8)
        if t >= 32768:
            t -= 65536
        ints[I_CW, j] = w
        ints[I_TARGET, j] = t
        i += 4
    for j in range(n):
        if not ints[I_ENABLED, j]:
            ints[I_TORQUE_ACTUAL, j] = 0
            flts[F_TAU, j] = 0.0
            continue
        lim = min(ints[I_MAX_TORQUE, j], 32767)
        permille = max(-lim, min(lim, ints[I_TARGET, j]))
        rated = ints[I_RATED, j] / 1000.0
        kt = flts[F_TORQUE_CONSTANT, j]
        current = permille / 1000.0 * rated / kt
        current = max(-flts[F_CURRENT_LIMIT, j], min(flts[F_CURRENT_LIMIT, j], current))
        ints[I_TORQUE_ACTUAL, j] = np.int64(np.rint(current * kt / rated * 1000.0))
        flts[F_TAU, j] = ints[I_DIRECTION, j] * current * kt * flts[F_JOINT_PER_MOTOR, j]
    return True


@njit(cache=True)
def _counts(x: float, direction: int, rad_per_count: float, offset: int) -> int:
    c = int(np.rint(direction * x / rad_per_count)) + offset
    return int(min(max(c, INT32_MIN), INT32_MAX))


@njit(cache=True)
def encode_tpdo1(q: F64, v: F64, qm: F64, held: B, ints: I64, flts: F64, out: U8, out_m: U8) -> bool:
    """Positions (rad), velocities (rad/s; 0 for a held joint) and motor angles (rad) -> counts
    (``I_POS``, ``I_VEL``, ``I_POS_M``), TPDO1 payloads (8 bytes per drive) in ``out`` and TPDO3
    payloads (4 bytes per drive) in ``out_m``. False (nothing written) when a value is not finite."""
    n = q.shape[0]
    for j in range(n):
        if not (math.isfinite(q[j]) and math.isfinite(v[j]) and math.isfinite(qm[j])):
            return False
    for j in range(n):
        d, rpc = ints[I_DIRECTION, j], flts[F_RAD_PER_COUNT, j]
        p = _counts(q[j], d, rpc, ints[I_OFFSET, j])
        w = 0 if held[j] else _counts(v[j], d, rpc, 0)
        m = _counts(qm[j], d, flts[F_RAD_PER_MOTOR_COUNT, j], 0)
        ints[I_POS, j] = p
        ints[I_VEL, j] = w
        ints[I_POS_M, j] = m
        for b in range(4):
            out[8 * j + b] = (p >> (8 * b)) & 0xFF
            out[8 * j + 4 + b] = (w >> (8 * b)) & 0xFF
            out_m[4 * j + b] = (m >> (8 * b)) & 0xFF
    return True


@njit(cache=True)
def all_finite(x: F64) -> bool:
    for j in range(x.shape[0]):  # noqa: SIM110 - a loop numba compiles, not a generator
        if not math.isfinite(x[j]):
            return False
    return True


@njit(cache=True)
def keep_if_finite(true: F64, q: F64, qm: F64, q_last: F64, qm_last: F64) -> bool:
    """Every value of ``true``, ``q`` and ``qm`` a number: ``q``, ``qm`` copied into ``q_last``,
    ``qm_last``, True. Else False, nothing written."""
    n = q.shape[0]
    for j in range(n):
        if not (math.isfinite(true[j]) and math.isfinite(q[j]) and math.isfinite(qm[j])):
            return False
    for j in range(n):
        q_last[j] = q[j]
        qm_last[j] = qm[j]
    return True


def warm_up() -> None:
    """Compile (or load from cache) the kernels before the drives answer their first SYNC: a first
    compile takes seconds, past the master's deadline. Positions may come read-only (a plant's view)."""
    n = 6
    z, b = np.zeros(n), np.zeros(n, dtype=bool)
    ints, flts = np.ones((I_ROWS, n), dtype=np.int64), np.ones((F_ROWS, n))
    ro = z.copy()
    ro.flags.writeable = False
    # the payloads as CyclicPath passes them: a writable view of a reused bytearray (a read-only
    # array is another specialisation, compiled at the first steady SYNC: seconds in a slow guest)
    apply_rpdo1(np.frombuffer(bytearray(4 * n), dtype=np.uint8), ints, flts)
    keeps_state(0, 0)
    for x in (z, ro):
        all_finite(x)
        for y in (z, ro):
            encode_tpdo1(x, y, y, b, ints, flts, np.zeros(8 * n, dtype=np.uint8), np.zeros(4 * n, dtype=np.uint8))
            for t in (z, ro):
                keep_if_finite(t, x, y, np.zeros(n), np.zeros(n))
