"""The simulated drives' per-SYNC arithmetic as compiled loops over the drives.

What :class:`~stoftsmc_drivers.simnode.SimNode` computes one drive at a time in Python
(``apply_sync``, ``joint_torque``, ``tpdo_frames``), for all drives in one call each, to
the same bits: RPDO1 payloads (0x6040 controlword u16, 0x6071 target torque i16 ‰)
into setpoints, setpoints into joint torque, sampled positions and velocities into
TPDO1 payloads (0x6064 i32 counts, 0x606C i32 counts/s, little-endian). Rounding is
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


@njit(cache=True)
def decode_rpdo1(raw: U8, present: B, cw: I64, target: I64) -> bool:
    """``raw``: 4 bytes per drive (those without ``present`` skipped) -> controlword, target ‰.

    True when every present controlword keeps an Operation Enabled drive there (enable
    operation, no fault-reset edge): the SYNC makes no 402 transition.
    """
    ok = True
    i = 0
    for j in range(present.shape[0]):
        if not present[j]:
            continue
        w = np.int64(raw[i]) | (np.int64(raw[i + 1]) << 8)
        t = np.int64(raw[i + 2]) | (np.int64(raw[i + 3]) << 8)
        if t >= 32768:
            t -= 65536
        cw[j] = w
        target[j] = t
        if (w & CW_ENABLE_MASK) != CW_ENABLE:
            ok = False
        i += 4
    return ok


@njit(cache=True)
def joint_torque(target: I64, max_torque: I64, rated_mnm: I64, torque_constant: F64, current_limit: F64,
                 joint_per_motor: F64, direction: I64, tau: F64, torque_actual: I64) -> None:
    """Operation Enabled drives: target ‰ (clamped to 0x6072) -> current (clamped) -> joint N·m; 0x6077 ‰."""
    for j in range(target.shape[0]):
        lim = min(max_torque[j], 32767)
        permille = max(-lim, min(lim, target[j]))
        rated = rated_mnm[j] / 1000.0
        kt = torque_constant[j]
        current = permille / 1000.0 * rated / kt
        current = max(-current_limit[j], min(current_limit[j], current))
        torque_actual[j] = np.int64(np.rint(current * kt / rated * 1000.0))
        tau[j] = direction[j] * current * kt * joint_per_motor[j]


@njit(cache=True)
def _counts(x: float, direction: int, rad_per_count: float, offset: int) -> int:
    c = int(np.rint(direction * x / rad_per_count)) + offset
    return int(min(max(c, INT32_MIN), INT32_MAX))


@njit(cache=True)
def encode_tpdo1(q: F64, v: F64, held: B, direction: I64, rad_per_count: F64, offset: I64,
                 pos: I64, vel: I64, out: U8) -> bool:
    """Positions (rad) and velocities (rad/s; 0 for a held joint) -> counts, and TPDO1 payloads
    (8 bytes per drive) in ``out``. False (nothing written) when a position or velocity is not finite."""
    n = q.shape[0]
    for j in range(n):
        if not (math.isfinite(q[j]) and math.isfinite(v[j])):
            return False
    for j in range(n):
        p = _counts(q[j], direction[j], rad_per_count[j], offset[j])
        w = 0 if held[j] else _counts(v[j], direction[j], rad_per_count[j], 0)
        pos[j] = p
        vel[j] = w
        for b in range(4):
            out[8 * j + b] = (p >> (8 * b)) & 0xFF
            out[8 * j + 4 + b] = (w >> (8 * b)) & 0xFF
    return True


@njit(cache=True)
def all_finite(x: F64) -> bool:
    for j in range(x.shape[0]):  # noqa: SIM110 - a loop numba compiles, not a generator
        if not math.isfinite(x[j]):
            return False
    return True


def warm_up() -> None:
    """Compile (or load from cache) the kernels before the drives answer their first SYNC: a first
    compile takes seconds, past the master's deadline. Positions may come read-only (a plant's view)."""
    n = 6
    z, i, b = np.zeros(n), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool)
    ro = z.copy()
    ro.flags.writeable = False
    decode_rpdo1(np.frombuffer(bytes(4 * n), dtype=np.uint8), ~b, i.copy(), i.copy())
    joint_torque(i, i + 1, i + 1, z + 1.0, z + 1.0, z + 1.0, i + 1, z.copy(), i.copy())
    for x in (z, ro):
        all_finite(x)
        for y in (z, ro):
            encode_tpdo1(x, y, b, i + 1, z + 1.0, i, i.copy(), i.copy(), np.zeros(8 * n, dtype=np.uint8))
