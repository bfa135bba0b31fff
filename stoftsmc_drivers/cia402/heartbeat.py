"""The master's heartbeat consumer: CiA 301 object 0x1016 semantics, kept on the master's side.

Each drive produces a heartbeat (0x700 + node, one byte: its NMT state) every
``bus.heartbeat_producer_ms`` (its 0x1017). The master consumes every drive's with
a per-drive consumer time ``bus.heartbeat_consumer_ms`` (0x1016:n would hold it on a
CANopen master): a drive is *alive* while its last heartbeat is younger than that
and, once it has reported Operational, it keeps reporting Operational. A drive that
resets (boot-up 0x00), drops to pre-operational (0x7F) or stopped (0x04), or falls
silent is lost; loss is latched until :meth:`HeartbeatConsumer.start` (a new run).

Unlike a drive's own 0x1016 (monitoring starts at the first heartbeat), the clock
starts at :meth:`start` (NMT start in ``configure()``): a drive that never sends a
heartbeat is lost after one consumer time, not watched forever.

No I/O, no clock: callers pass ``time.monotonic_ns()``. :meth:`check` allocates nothing.
"""

from __future__ import annotations

import numpy as np

from . import rt_kernels as K
from .frames import NmtState


class HeartbeatConsumer:
    """Per-drive heartbeat timeout over ``n`` drives; ``timeout_ms`` is the consumer time."""

    def __init__(self, n: int, timeout_ms: float):
        self.n = n
        self.timeout_ns = int(timeout_ms * 1_000_000)
        self.watching = False
        self.last_ns = np.zeros(n, dtype=np.int64)      # time of each drive's last heartbeat
        self.state = np.full(n, -1, dtype=np.int64)      # NMT state it reported (-1: none since start)
        self.armed = np.zeros(n, dtype=bool)             # it has reported Operational since start
        self.ok = np.ones(n, dtype=bool)                 # latched: False once lost
        self.lost_age_ns = np.zeros(n, dtype=np.int64)   # age of its last heartbeat when lost (0: bad state)

    def start(self, now_ns: int) -> None:
        """Start watching every drive from ``now_ns`` (after NMT start)."""
        self.last_ns[:] = now_ns
        self.state[:] = -1
        self.armed[:] = False
        self.ok[:] = True
        self.lost_age_ns[:] = 0
        self.watching = True

    def stop(self) -> None:
        """Stop watching (the master resets the drives' communication on its way out)."""
        self.watching = False

    def on_heartbeat(self, j: int, state: int, now_ns: int) -> None:
        """A heartbeat of drive ``j`` reporting NMT ``state`` arrived at ``now_ns``."""
        self.last_ns[j] = now_ns
        self.state[j] = state
        if state == NmtState.OPERATIONAL:
            self.armed[j] = True

    def check(self, now_ns: int, alive: np.ndarray) -> None:
        """[RT] Write each drive's liveness into ``alive`` (bool, (n,)); latch the ones lost now."""
        if not self.watching:
            alive[:] = self.ok
            return
        K.heartbeat_check(now_ns, self.last_ns, self.state, self.armed, self.ok, self.lost_age_ns, self.timeout_ns,
                          int(NmtState.OPERATIONAL), alive)

    def describe(self, j: int) -> str:
        """[non-RT] Why drive ``j`` is lost, in CANopen words ("" while alive)."""
        if self.ok[j]:
            return ""
        to = self.timeout_ns / 1e6
        if self.lost_age_ns[j]:
            return f"heartbeat lost: none for {self.lost_age_ns[j] / 1e6:.0f} ms (consumer time {to:g} ms)"
        s = int(self.state[j])
        try:
            name = NmtState(s).name
        except ValueError:
            name = "unknown NMT state"
        return f"heartbeat reports {name} (0x{s:02X}), not OPERATIONAL"
