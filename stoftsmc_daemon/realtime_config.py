"""The ``realtime`` section: where the daemon's helper threads run beside the real-time loop.

``helper_priority``: the SCHED_FIFO priority of the daemon's long-lived threads beside the loop that run
Python (the command port's, the live view's publisher, the drive master's heartbeat), below the loop's
(``stoftsmc run --rt-priority``, default 50). At normal policy such a thread, preempted by another
process while it held the GIL, held the loop's wake-up for that process's time slice
(docs/benchmarks.md); at a real-time priority nothing but the loop preempts it, and a helper whose
work a client drives caps its own CPU share (:mod:`stoftsmc_base.duty`), so a flood takes no more than
that from the normal processes. 0: normal policy. Where real-time policies are refused, or with
``--rt-priority 0``, the helpers run at normal policy whatever the value.
"""

from __future__ import annotations

from stoftsmc_base.config_schema import Number, Section

HELPER_PRIORITY = 1       # the lowest SCHED_FIFO priority: above every normal process, below everything RT


class RealtimeSection(Section):
    helper_priority: Number(0, 98, integer=True) = HELPER_PRIORITY   # SCHED_FIFO of helper threads; 0: normal
