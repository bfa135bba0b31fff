"""Where a helper thread runs beside the real-time loop: its scheduling policy and its CPUs.

The daemon's loop is its main thread, at SCHED_FIFO (``stoftsmc_daemon.loop.setup_realtime``). A
thread that can hold the GIL can delay the loop's wake-up: the loop, woken on time, waits for the
GIL. At normal policy a helper that another process preempts while it holds the GIL holds the loop
for that process's time slice (docs/benchmarks.md: the loop's wake-up p99 2.4-2.6 ms with clients,
0.3 ms with the helpers at SCHED_FIFO 1). So the helpers run at a SCHED_FIFO priority below the
loop's (``realtime.helper_priority``): no normal process preempts one, the loop does. A helper whose
work a client drives caps its own CPU share (:mod:`.duty`), which bounds what a flood takes at that
priority from the normal processes (the log writer among them).

A thread inherits its creator's policy, priority and affinity: the helpers started after the loop's
set-up would run at the loop's priority, on its pinned CPU. Each calls :func:`leave_realtime_to_loop`
first. The set-up records what that applies (:func:`place_helpers`); without a set-up it only drops
a real-time policy.
"""

from __future__ import annotations

import os

_PROCESS_CPUS: set[int] | None = None   # the CPUs the process had before the loop was pinned (None: no set-up)
_LOOP_CPUS: set[int] = set()            # the loop's pinned CPUs (none: not pinned)
_PRIORITY = 0                           # the helpers' SCHED_FIFO priority (0: normal policy)


def place_helpers(process_cpus: set[int], loop_cpus: set[int] | None, priority: int) -> None:
    """[start-up] What :func:`leave_realtime_to_loop` applies from now on; the loop's set-up calls it with
    the CPUs it found (kept from its first call: a later one runs pinned already), the CPUs it pinned
    the loop to (None: not pinned now, the last pinning stays) and the helpers' priority."""
    global _PROCESS_CPUS, _LOOP_CPUS, _PRIORITY
    if _PROCESS_CPUS is None:
        _PROCESS_CPUS = set(process_cpus)
    if loop_cpus is not None:
        _LOOP_CPUS = set(loop_cpus)
    _PRIORITY = int(priority)


def helper_cpus() -> set[int] | None:
    """The process's CPUs less the loop's when it is pinned and others remain (None: no set-up)."""
    if not _PROCESS_CPUS:
        return None
    return (_PROCESS_CPUS - _LOOP_CPUS) or _PROCESS_CPUS


def leave_realtime_to_loop(priority: int | None = None) -> None:
    """[non-RT] Call first in a helper thread: SCHED_FIFO ``priority`` (None: the helpers' one the loop's
    set-up recorded; 0: the normal policy) and :func:`helper_cpus`.

    Off the loop's pinned CPU at any policy: run between ticks, a helper evicts the loop's working set
    from that CPU's caches. ``SCHED_RESET_ON_FORK``: a thread or process the helper starts (a library's
    pool) runs at normal policy, not at a real-time priority without a cap on its CPU time.
    Where real-time policies are refused (no privilege: then the loop's own was refused and the recorded
    priority is 0), the helper stays at normal policy.
    """
    prio = _PRIORITY if priority is None else int(priority)
    cpus = helper_cpus()
    fifo = prio > 0 and _set_policy(os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, prio)
    if not fifo and os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK != os.SCHED_OTHER:
        _set_policy(os.SCHED_OTHER, 0)     # lowering one's own policy is always allowed
    try:
        if cpus and os.sched_getaffinity(0) != cpus:
            os.sched_setaffinity(0, cpus)
    except OSError:       # an affinity refused: stays as is
        pass


def _set_policy(policy: int, priority: int) -> bool:
    """This thread's policy; False where refused (a real-time policy without the privilege)."""
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except OSError:
        return False
    return True
