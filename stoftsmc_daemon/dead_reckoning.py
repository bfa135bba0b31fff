"""The joint positions the law sees on a tick whose feedback did not come: dead reckoning.

A drive whose TPDO missed the deadline has still moved. Holding its last position shows the
law an error that grows by v·h every stale tick (the reference moves on, the position does
not); the law pushes against that error, the real arm follows the push, and when feedback
returns the arm is ahead of the reference. The last complete sample moved on at its own
velocity, q + v·age·h, is off only by ½·a·(age·h)². Only for a while: the velocity is a
sample, and the torque applied since changes the real one, so past ``max_age_s``
(``safety.extrapolate_stale_s``, 10 ms: longer than this host's ~7 ms stalls) the estimate
stays where it got. Unbounded, a run of 50 stale ticks at 0.08 rad/s showed joint 6 an error
growing to 0.4° that the law answered with its full 28 N·m, and the real wrist left at 16 rad/s
(a loop_bench run on udp_multicast, whose answers mostly miss the deadline). The record flags
the tick stale (FLAG_STALE_FEEDBACK); its ``q`` is this estimate, i.e. what the law ran on
(replay re-runs it).
"""

from __future__ import annotations

from stoftsmc_base.jit import njit

EXTRAPOLATE_S = 0.01   # s, the default horizon (safety.extrapolate_stale_s)


@njit(cache=True)
def dead_reckon(k, h, max_age_s, q, v, missing, late, k_late, q_fresh, v_fresh, k_fresh, out):
    """[RT] ``out[j]`` = q[j] where fresh, else the last fresh sample moved on to tick ``k``,
    by at most ``max_age_s`` of motion. Returns the stale joints as bits (bit j: ``missing[j]``).

    q_fresh, v_fresh, k_fresh (tick index, -1 = none yet) hold each joint's last complete
    sample and are updated here. A joint without any fresh sample yet keeps ``q[j]``.
    ``late[j]``: joint j's q/v are its answer to the previous tick ``k_late``, received after that
    tick's deadline (Feedback.late): a real sample of tick ``k_late``, the base from then on. On a
    host whose exchange runs at its deadline most answers come so; without them a run of stale ticks
    was moved on from a sample ever older, then held (a wrist kicked to its speed limit).
    """
    bits = 0
    for j in range(q.shape[0]):
        if missing[j]:
            bits |= 1 << j
            if late[j] and k_late > k_fresh[j]:
                q_fresh[j] = q[j]
                v_fresh[j] = v[j]
                k_fresh[j] = k_late
        if not missing[j]:
            q_fresh[j] = q[j]
            v_fresh[j] = v[j]
            k_fresh[j] = k
            out[j] = q[j]
        elif k_fresh[j] >= 0:
            out[j] = q_fresh[j] + v_fresh[j] * min((k - k_fresh[j]) * h, max_age_s)
        else:
            out[j] = q[j]
    return bits


def warm_up() -> None:
    """Compile (or load from cache) the kernel before a real-time loop starts."""
    import numpy as np

    z, b, kk = np.zeros(6), np.zeros(6, dtype=bool), np.full(6, -1, dtype=np.int64)
    dead_reckon(0, 1e-3, EXTRAPOLATE_S, z, z, b, b, -1, z.copy(), z.copy(), kk, z.copy())
