"""The per-tick exchange [RT]: SYNC out, TPDOs in, torques -> RPDO1s, brakes, quick stop."""

from __future__ import annotations

import time

import numpy as np

from ..feedback import Feedback
from . import frames as c
from . import rt_kernels as K
from .heartbeat_producer import HeartbeatProducer
from .sync_counter import OVERFLOW, advance

# SYNCs after a miss in which its answer is still owed (collect): a drive held off answers only the newest
# of its queued SYNCs (sim/drive.py's _on_sync; a real drive's TPDO buffer holds one), so a missed answer
# comes within a few SYNCs or never (a lost frame), and one older than a few periods is of no use to the
# control. 4 is the fewest that lets a drive trailing a SYNC behind catch up 4 ticks after its miss
# (tests/test_late_answers.py); past it two answers in a tick are a duplicate (a twin node shows again).
OWED_TICKS = 4


class RtExchange(HeartbeatProducer):
    def sync(self, periods: int = 1) -> None:
        """[RT] Drain frames left from the last tick (counted late), then SYNC on every channel.

        The SYNC's counter advances by ``periods``: the periods since the last SYNC
        (more than 1 after ticks skipped by an overrun; see :mod:`.sync_counter`).
        Also sends the master's heartbeat (0x700 + master_node_id) when due; outside the
        cyclic loop (:meth:`set_cyclic`) a thread sends it too, so start-up pauses are covered.
        """
        fb = self.feedback
        fb.events.clear()            # before draining: events that came between ticks belong to this one
        self._in_tick = False
        assert fb.late is not None                        # Feedback.__post_init__ sets it
        fb.late[:] = False           # the late answers to the last SYNC, drained now (frame_decoding)
        self._poll(0, until_done=False)
        for j in range(self.n):
            self._got1[j] = False
            self._got2[j] = False
            self._got3[j] = False
        assert fb.duplicate is not None                   # Feedback.__post_init__ sets it
        fb.duplicate[:] = False
        self._pending = self._per_tick * self.n
        self._in_tick = True
        now = time.monotonic_ns()
        self.sync_counter = advance(self.sync_counter, periods, OVERFLOW)
        self._sync_msg.data[0] = self.sync_counter
        send = self._send
        for b in self._bus_list:
            send(b, self._sync_msg)
        if now >= self._hb_next_ns:
            self._heartbeat_if_due(now)
        fb.tick += 1

    def collect(self, deadline_ns: int) -> Feedback:
        """[RT] Wait for this tick's TPDOs until ``deadline_ns`` (time.monotonic_ns()), return the Feedback.

        ``fb.missing[j]`` is True when TPDO1 of drive j did not arrive (with
        ``statusword: every_sync`` or TPDO2, with ``feedback: dual`` or TPDO3); its q/v
        (and ``fb.q_motor``) then keep the last values received. ``fb.enabled``/``fb.fault``
        follow the last TPDO2 received.
        """
        self._poll(deadline_ns, until_done=True)
        if not self._sw_every_sync:
            self._poll(0, until_done=False)      # statusword events already queued behind the TPDO1s
        self._in_tick = False
        fb = self.feedback
        got1, got2, got3 = self._got1, self._got2, self._got3
        every, dual = self._sw_every_sync, self._dual
        # A drive that sent no TPDO1 (TPDO3) to this SYNC owes that answer for OWED_TICKS ticks: drained
        # before the next SYNC if it comes then; else it may come after it, before that tick's, or trail
        # one SYNC behind from then on. A second answer in a tick from a drive that owes one is that
        # tick's own and the first was the late one (frame_decoding); the owed answer is then paid, as by
        # a drained one. In the next tick the first answer is held: it does not complete the tick, so the
        # second can come. A TPDO carries no SYNC counter: a single answer stays ambiguous and is kept as
        # the tick's (after a lost frame it is; the answer lost is owed no longer than OWED_TICKS, so a
        # twin node's double answers are a duplicate again from then on).
        hold1, hold3, owed1, owed3 = self._hold1, self._hold3, self._owed1, self._owed3
        until = fb.tick + OWED_TICKS
        for j in range(self.n):
            fb.missing[j] = not (got1[j] and (got2[j] or not every) and (got3[j] or not dual))
            hold1[j] = not got1[j]
            hold3[j] = dual and not got3[j]
            if hold1[j]:
                owed1[j] = until
            if hold3[j]:
                owed3[j] = until
        K.decode(self._pos, self._vel, self._offset, self._k_pos, self.statusword, fb.q, fb.v, fb.enabled, fb.fault)
        if dual:
            assert fb.q_motor is not None                 # Feedback.__post_init__ sets it
            K.scale(self._posm, self._k_motor, fb.q_motor)
        assert fb.alive is not None                   # Feedback.__post_init__ sets it
        self.heartbeats.check(time.monotonic_ns(), fb.alive)
        return fb

    def write(self, tau: np.ndarray) -> np.ndarray:
        """[RT] Joint torques (N·m, (n,)) -> RPDO1 per drive; returns the commanded current (A, (n,)).

        Current = direction·τ / (gear·efficiency·kt), clamped to ±current_limit, sent
        as 0x6071 ‰ of 0x6076; the returned current is the one that ‰ value means.
        Non-finite torques are sent as zero.
        """
        cur = self._to_permille(tau, self._tmp)
        self._send_rpdos(self._tmp)
        return cur

    def _to_permille(self, tau: np.ndarray, out: np.ndarray) -> np.ndarray:
        """[RT] N·m -> 0x6071 ‰ into ``out``; returns ``self.current`` (A) that the ‰ value means."""
        K.torque_to_permille(tau, self._amp_per_nm, self._limit, self._permille_per_amp, out, self.current)
        return self.current

    def engage_brakes(self) -> None:
        """[RT-safe] Controlword Disable Operation (0x0007) from the next write() on, every drive.

        CiA 402 drives with automatic brake control answer the way out of Operation
        Enabled by closing the holding brake (0x60FE:01 bit 0, "set brake"), keeping the
        commanded torque for the brake's engage time, then switching torque off
        (Switched On). Keep writing the holding torque until then.
        """
        for j in range(self.n):
            self._cw[j] = c.Cw.SWITCH_ON

    def _send_rpdos(self, permille: np.ndarray) -> None:
        pack, cw = c.RPDO1.pack_into, self._cw
        for j, msg in enumerate(self._rpdo):
            pack(msg.data, 0, cw[j], int(permille[j]))
        send = self._send_many
        for b, msgs in self._rpdo_groups:
            send(b, msgs)

    def zero_and_quick_stop(self) -> None:
        """[RT-safe] RPDOs with zero torque and controlword Quick Stop, then a SYNC so they act now.

        The SYNC starts a tick (the drives answer with TPDOs): call collect() to
        read them, then disable().
        """
        self._need_open()
        self.current[:] = 0.0
        self._tmp[:] = 0.0
        for j in range(self.n):
            self._cw[j] = c.Cw.QUICK_STOP
        self._send_rpdos(self._tmp)
        self.sync()
