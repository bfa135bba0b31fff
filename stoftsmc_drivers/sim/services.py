"""A simulated drive's CiA 301 error and heartbeat services: EMCY (§7.2.7), heartbeat (§7.2.8.3.2).

A part of :class:`~stoftsmc_drivers.sim.node.SimNode` (its base class), kept apart to keep each file small.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..cia402 import emcy
from ..cia402 import frames as c
from ..cia402.frames import NmtState, State

if TYPE_CHECKING:
    from .od_server import Obj

EMCY_HEARTBEAT = 0x8130
EMCY_NMT = 0x8100        # communication, generic: the master's NMT ended the connection
ERR_REG_GENERIC, ERR_REG_CURRENT, ERR_REG_COMM = 0x01, 0x02, 0x10
# 0x6007 abort connection option codes (CiA 402 §6.5.2)
ABORT_NO_ACTION, ABORT_FAULT, ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP = 0, 1, 2, 3


class Services:
    """EMCY and heartbeat of one drive; the dictionary, the NMT and 402 states are the node's."""

    node_id: int
    silent: bool
    nmt: NmtState
    od: dict[tuple[int, int], Obj]
    _master_seen_s: float | None
    _hb_next_s: float
    _pending_emcy_reset: bool

    if TYPE_CHECKING:
        @property
        def state(self) -> State: ...

        @state.setter
        def state(self, s: State) -> None: ...

        def _write(self, key: tuple[int, int], obj: Obj, value: int) -> None: ...

    def bootup(self) -> list[tuple[int, bytes]]:
        return self._out(c.HEARTBEAT_BASE, bytes([NmtState.BOOTUP]))

    def _out(self, base: int, data: bytes) -> list[tuple[int, bytes]]:
        return [] if self.silent else [(base + self.node_id, data)]

    def fault(self, code: int, register: int = ERR_REG_GENERIC, vendor: bytes = b"") -> list[tuple[int, bytes]]:
        """Enter Fault Reaction Active (torque ramps to zero) and send the EMCY."""
        self.state = State.FAULT_REACTION_ACTIVE
        self.od[(c.OD_ERROR_REGISTER, 0)].value = register
        self.od[(c.OD_ERROR_CODE, 0)].value = code
        return self._out(c.EMCY_BASE, emcy.encode(code, register, vendor))

    def pending_emcy_reset(self) -> list[tuple[int, bytes]]:
        """CiA 301: an EMCY with code 0x0000 when the error is cleared."""
        if self._pending_emcy_reset:
            self._pending_emcy_reset = False
            return self._out(c.EMCY_BASE, emcy.encode(0x0000, 0))
        return []

    # ------------------------------------------------------------------ heartbeat (CiA 301 §7.2.8.3.2)
    def on_master_heartbeat(self, node: int, now_s: float) -> None:
        if node == (self.od[(c.OD_HEARTBEAT_CONSUMER, 1)].value >> 16) & 0x7F:
            self._master_seen_s = now_s

    def check_consumer(self, now_s: float) -> list[tuple[int, bytes]]:
        """Heartbeat loss: monitoring starts at the first heartbeat; on timeout 0x6007 decides."""
        ms = self.od[(c.OD_HEARTBEAT_CONSUMER, 1)].value & 0xFFFF
        if not ms or self._master_seen_s is None or now_s - self._master_seen_s <= ms / 1000.0:
            return []
        self._master_seen_s = None     # one event per loss
        self.abort_connection(EMCY_HEARTBEAT)
        if self.nmt == NmtState.STOPPED:
            return []                  # CiA 301: no EMCY in Stopped
        return self._out(c.EMCY_BASE, emcy.encode(EMCY_HEARTBEAT, ERR_REG_COMM))

    def abort_connection(self, code: int) -> bool:
        """The reaction 0x6007 names to a lost connection (heartbeat loss, NMT Stopped entered, reset
        communication) while the drive is enabled (CiA 402 §6.5.2): 1 fault (error code ``code``;
        the caller sends the EMCY), 2 the disable voltage command (torque on until the brake holds),
        3 the quick stop command; 0 nothing; a negative (manufacturer-specific) code is a fault here.
        Returns True if the drive faulted."""
        if self.state not in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            return False
        option = self.od[(c.OD_ABORT_CONNECTION, 0)].value
        if option in (ABORT_DISABLE_VOLTAGE, ABORT_QUICK_STOP):
            # executed as that command in 0x6040 (it reads back so): the brake's hold, the quick
            # stop's ramp and the master's next controlword then work as for a written command
            cw = c.Cw.DISABLE_VOLTAGE if option == ABORT_DISABLE_VOLTAGE else c.Cw.QUICK_STOP
            key = (c.OD_CONTROLWORD, 0)
            self._write(key, self.od[key], int(cw))
            return False
        if option == ABORT_NO_ACTION:
            return False
        self.fault(code, ERR_REG_COMM)
        return True

    def heartbeat(self, now_s: float) -> list[tuple[int, bytes]]:
        ms = self.od[(c.OD_HEARTBEAT_PRODUCER, 0)].value
        if not ms or now_s < self._hb_next_s:
            return []
        self._hb_next_s = now_s + ms / 1000.0
        return self._out(c.HEARTBEAT_BASE, bytes([self.nmt]))
