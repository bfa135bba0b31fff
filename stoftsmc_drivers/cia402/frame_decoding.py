"""The CiA 402 master's receive path [RT]: one frame -> the per-tick buffers, the statusword,
drive events (EMCY, heartbeat state) and the SDO inbox, by the receive table built in ``open()``."""

from __future__ import annotations

import time

import can

from ..feedback import EventKind
from . import emcy as emcy_mod
from . import frames as c
from .master_state import NOT_OWED, Cia402State

# Receive-table kinds.
RX_OWN, RX_TPDO1, RX_TPDO2, RX_EMCY, RX_HEARTBEAT, RX_SDO, RX_TPDO3 = range(7)


class FrameDecoding(Cia402State):
    def _on_frame(self, bus: can.BusABC, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.feedback.counters.error_frames += 1
        elif msg.is_extended_id or msg.is_remote_frame:
            self.feedback.counters.unknown_id += 1    # CiA 301 uses 11-bit data frames only
        else:
            self._on_data(bus, msg.arbitration_id, msg.data)

    def _on_data(self, bus: can.BusABC, cob: int, data: bytes | bytearray) -> None:
        fb = self.feedback
        entry = self._tables[bus].get(cob)
        if entry is None:
            fb.counters.unknown_id += 1
            return
        kind, j = entry
        if kind == RX_TPDO1:
            if len(data) != 8:
                fb.counters.bad_dlc += 1
            elif not self._in_tick:
                fb.counters.late += 1
                self._owed1[j] = NOT_OWED
                self._hold1[j] = False
                if fb.missing[j]:
                    # the answer its last tick missed: still the sample of that SYNC's instant, kept as
                    # the drive's last values and marked late for dead reckoning (Feedback.late)
                    pos, vel = c.TPDO1.unpack(data)
                    self._pos[j] = pos
                    self._vel[j] = vel
                    assert fb.late is not None                    # Feedback.__post_init__ sets it
                    fb.late[j] = True
            elif self._own_answer(j, self._got1, self._owed1, self._hold1):
                pos, vel = c.TPDO1.unpack(data)
                self._pos[j] = pos
                self._vel[j] = vel
        elif kind == RX_TPDO3:
            # the motor encoder (0x60E4:01), the same rules as TPDO1 (whose late flag covers both)
            if len(data) != 4:
                fb.counters.bad_dlc += 1
            elif not self._in_tick:
                fb.counters.late += 1
                self._owed3[j] = NOT_OWED
                self._hold3[j] = False
                if fb.missing[j]:
                    self._posm[j] = c.TPDO3.unpack(data)[0]
            elif self._own_answer(j, self._got3, self._owed3, self._hold3):
                self._posm[j] = c.TPDO3.unpack(data)[0]
        elif kind == RX_TPDO2:
            if len(data) != 2:
                fb.counters.bad_dlc += 1
            elif not self._sw_every_sync:
                # event-driven: any time, any number per tick; the latest wins
                self.statusword[j] = c.TPDO2.unpack(data)[0]
                self._sw_seen[j] = True
            elif not self._in_tick:
                fb.counters.late += 1
            elif self._got2[j]:
                fb.counters.duplicate += 1
            else:
                self.statusword[j] = c.TPDO2.unpack(data)[0]
                self._sw_seen[j] = True
                self._got2[j] = True
                self._pending -= 1
        elif kind == RX_EMCY:
            e = emcy_mod.decode(bytes(data))
            if e is None:
                fb.counters.bad_dlc += 1
            else:
                code, register = e[0], e[1]
                fb.events.add(j, EventKind.RESET if code == 0 else EventKind.FAULT, code, register)
                self._last_emcy[j] = (code, register)
        elif kind == RX_HEARTBEAT:
            if len(data) != 1:
                fb.counters.bad_dlc += 1
            else:
                state = data[0] & 0x7F
                self.heartbeats.on_heartbeat(j, state, time.monotonic_ns())
                if state != self._nmt_state[j]:
                    self._nmt_state[j] = state
                    fb.events.add(j, EventKind.HEARTBEAT, state)
        elif kind == RX_SDO:
            if len(data) != 8:
                fb.counters.bad_dlc += 1
            else:
                self._sdo_inbox[j] = bytes(data)

    def _own_answer(self, j: int, got: list[bool], owed: list[int], hold: list[bool]) -> bool:
        """[RT] Drive j's TPDO1 or TPDO3 (``got``/``owed``/``hold`` of that TPDO) in the tick: True when it is
        the tick's own answer (the caller keeps its values), False for a duplicate (counted)."""
        if not got[j]:
            got[j] = True
            if not hold[j]:               # held: the first answer after a miss may be the late one
                self._pending -= 1
            return True
        fb = self.feedback
        if owed[j] < fb.tick:             # none owed, or owed too long ago (OWED_TICKS)
            fb.counters.duplicate += 1
            assert fb.duplicate is not None                   # Feedback.__post_init__ sets it
            fb.duplicate[j] = True
            return False
        # a second answer from a drive that owes one (RtExchange.collect): the first was a missed SYNC's
        # (late), this one is this SYNC's and replaces it
        fb.counters.late += 1
        owed[j] = NOT_OWED
        if hold[j]:
            hold[j] = False
            self._pending -= 1
        return True
