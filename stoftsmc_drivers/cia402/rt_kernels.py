"""The drive layer's per-tick arithmetic as compiled loops over the drives.

Seven six-element numpy calls each way cost ~12 µs warm and several times that with
cold caches; one compiled call costs well under 1 µs. The CiA 402 master's unit conversions: Scaling per drive ``j``
(``drive_scaling`` in the config): q = (counts − offset) · k_pos, v = counts/s · k_pos;
current = τ · amp_per_nm clamped to ±limit, sent as ‰ of the rated torque (0x6071).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from stoftsmc_base.jit import njit

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U16 = npt.NDArray[np.uint16]
B = npt.NDArray[np.bool_]


@njit(cache=True)
def decode(pos: I64, vel: I64, offset: I64, k_pos: F64, statusword: U16, q: F64, v: F64,
           enabled: B, fault: B) -> None:
    """Counts -> rad, rad/s; statusword (0x6041) -> Operation Enabled and Fault / Fault Reaction Active."""
    for j in range(q.shape[0]):
        q[j] = (pos[j] - offset[j]) * k_pos[j]
        v[j] = vel[j] * k_pos[j]
        sw = statusword[j]
        enabled[j] = (sw & 0x6F) == 0x27          # Operation Enabled (Table 30): x01x 0111
        low = sw & 0x4F
        fault[j] = low == 0x08 or low == 0x0F     # Fault (x0xx 1000), Fault Reaction Active (x0xx 1111)


@njit(cache=True)
def scale(counts: I64, k: F64, out: F64) -> None:
    """Counts -> rad: the motor encoder's 0x60E4:01 (zero at the joint's zero, no offset)."""
    for j in range(out.shape[0]):
        out[j] = counts[j] * k[j]


@njit(cache=True)
def torque_to_permille(tau: F64, amp_per_nm: F64, limit: F64, permille_per_amp: F64, permille: F64,
                       current: F64) -> None:
    """N·m -> 0x6071 ‰ (int16, rounded half to even) into ``permille``; ``current`` (A) = what that ‰ means.

    Non-finite torques become zero; the current is clamped to ±limit before rounding.
    """
    for j in range(tau.shape[0]):
        c = tau[j] * amp_per_nm[j]
        if not math.isfinite(c):
            c = 0.0
        lim = limit[j]
        c = min(max(c, -lim), lim)
        p = np.rint(c * permille_per_amp[j])
        p = min(max(p, -32768.0), 32767.0)
        permille[j] = p
        current[j] = p / permille_per_amp[j]


@njit(cache=True)
def heartbeat_check(now_ns: int, last_ns: I64, state: I64, armed: B, ok: B, lost_age_ns: I64, timeout_ns: int,
                    operational: int, alive: B) -> None:
    """alive[j] = heartbeat younger than the consumer time, and Operational once it has been; latched in ``ok``.

    A drive lost now gets ``lost_age_ns`` = its heartbeat's age if it timed out, 0 for a bad state.
    """
    for j in range(alive.shape[0]):
        age = now_ns - last_ns[j]
        a = age <= timeout_ns and not (armed[j] and state[j] != operational) and ok[j]
        alive[j] = a
        if ok[j] and not a:
            ok[j] = False
            lost_age_ns[j] = age if age > timeout_ns else 0


def warm_up() -> None:
    """Compile (or load from cache) the kernels before a real-time loop starts (and before the
    drives' heartbeat consumers run: a first compile takes seconds)."""
    z, i, u = np.zeros(6), np.zeros(6, dtype=np.int64), np.zeros(6, dtype=np.uint16)
    b = np.zeros(6, dtype=bool)
    decode(i, i, i, z, u, z, z.copy(), b, b.copy())
    scale(i, z, z.copy())
    torque_to_permille(z, z + 1.0, z + 1.0, z + 1.0, z.copy(), z.copy())
    heartbeat_check(0, i, i.copy(), b.copy(), ~b, i.copy(), 1, 5, b.copy())
