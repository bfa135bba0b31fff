"""Words for a drive's state and events: 402 state and statusword, heartbeat, EMCY code and register."""

from __future__ import annotations

from ..feedback import DriveEvent, EventKind
from . import emcy as emcy_mod
from . import frames as c
from .master_state import Cia402State


class StateText(Cia402State):
    def _describe(self, j: int, state: c.State | None) -> str:
        if state is None and self.feedback.missing[j]:
            what = "/".join(("TPDO1",) + ("TPDO2",) * self._sw_every_sync + ("TPDO3",) * self._dual)
            return f"{self._where[j]}: no feedback ({what}) after SYNC"
        if state is None and not self._sw_seen[j]:
            return (f"{self._where[j]}: no feedback of the statusword (TPDO2, sent on change and on "
                    f"NMT start) since configure()")
        out = f"{self._where[j]} stuck in {self._describe_state(j)}"
        code, register = self._last_emcy[j]
        if code > 0:
            out += f", last {self._emcy_text(j, code, register)}"
        return out

    def _describe_state(self, j: int) -> str:
        sw = int(self.statusword[j])
        state = c.state_of(sw)
        out = f"{state.name if state is not None else 'undefined state'} (statusword 0x{sw:04X})"
        lost = self.heartbeats.describe(j)
        return f"{out}, {lost}" if lost else out

    def _emcy_text(self, j: int, code: int, register: int) -> str:
        return (f"EMCY from {self._where[j]}: 0x{code:04X} {emcy_mod.describe_code(code)}, "
                f"error register 0x{register:02X}")

    def _describe_event(self, e: DriveEvent) -> str:
        if e.kind == EventKind.HEARTBEAT:
            try:
                name = c.NmtState(e.code).name
            except ValueError:
                name = "unknown NMT state"
            return f"heartbeat from {self._where[e.joint]}: {name} (0x{e.code:02X})"
        return self._emcy_text(e.joint, e.code, e.info)
