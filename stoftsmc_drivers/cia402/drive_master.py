"""CiA 402 cyclic-synchronous-torque master over raw python-can frames.

Set-up (non-RT) uses canopen's SDO client (expedited and segmented transfers) on the buses
this master already owns, with threads of its own that end before the first tick
(:mod:`stoftsmc_drivers.cia402.od_client`); the per-tick path is raw frames:
SYNC out, TPDO1 (position, velocity) in, RPDO1 out, packed with the
precompiled structs of :mod:`stoftsmc_drivers.cia402.frames`. The statusword comes in TPDO2,
event-driven (sent by the drive when it changes, and once on NMT start) with
``bus.cia402.statusword: on_change`` (default), or every SYNC with ``every_sync``.
See :mod:`stoftsmc_drivers.base` for the life cycle.

With ``on_change`` a tick is complete when every drive's TPDO1 is in; TPDO2
is decoded whenever it arrives (between ticks too: never "late"), and the
master keeps the last statusword (``master.statusword``), from which
``fb.enabled`` and ``fb.fault`` follow. On a real bus TPDO2 (0x280 + n) loses
arbitration to every TPDO1 (0x180 + n), so a changed statusword may reach the
feedback one tick after the SYNC that changed it; EMCYs are decoded at once.

A tick as the daemon runs it::

    master.sync()                       # drain stale frames, SYNC on every channel
    fb = master.collect(deadline_ns)    # TPDO1s of this SYNC -> fb.q, fb.v, fb.missing; enabled/fault
                                        # from the latest statusword; EMCYs -> fb.events
    tau = law(...)
    current = master.write(tau)         # RPDOs; the drives apply them at the next SYNC
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import can
import numpy as np

from stoftsmc_base.errors import DriveError, FaultLatched

from ..base import DriveEvent, DriveMasterBase, EventKind, Feedback
from ..bus_config import BusConfig
from ..framespec import FrameSpec
from . import emcy as emcy_mod
from . import frames as c
from . import rt_kernels as K
from . import sdo
from .heartbeat import HeartbeatConsumer
from .sdo_setup import ObjectWrite, SdoWrite, cia402_options, setup_writes, vendor_writes
from .sync_counter import OVERFLOW, advance, sync_writes

log = logging.getLogger(__name__)

# Receive-table kinds.
_OWN, _TPDO1, _TPDO2, _EMCY, _HEARTBEAT, _SDO = range(6)
_SDO_ATTEMPTS = 3          # a drive still booting (or a slow QEMU guest) may miss the first request
_CONTROL_POLL_S = 0.05     # s, upper bound of one enable()/disable() round


class Cia402Master(DriveMasterBase):
    """Master for CiA 402 drives in mode 10 (cyclic synchronous torque), one SYNC per channel."""

    def __init__(self, bus_cfg: BusConfig, h: float):
        super().__init__(bus_cfg, h)
        n = self.n
        d = bus_cfg.drives
        # 1-based, as the safety checks name joints
        self._where = [f"joint {x.joint + 1} (node {x.node_id} on {x.channel})" for x in d]
        # Scaling per drive (float64, (n,)), for the compiled conversions of :mod:`.kernels`.
        s = self.scaling
        self._offset = np.array([x.offset_counts for x in s], dtype=np.int64)
        self._k_pos = np.array([x.direction * x.rad_per_count for x in s])
        self._amp_per_nm = np.array([x.direction / (x.joint_per_motor * x.torque_constant) for x in s])
        self._limit = np.array([x.current_limit for x in s])
        self._permille_per_amp = np.array([x.torque_constant / x.rated_torque * 1000.0 for x in s])
        # Raw per-tick feedback written by _on_frame.
        self._pos = np.zeros(n, dtype=np.int64)
        self._vel = np.zeros(n, dtype=np.int64)
        self._got1 = [False] * n
        self._got2 = [False] * n
        self._sw_every_sync = cia402_options(bus_cfg).statusword == "every_sync"
        self._per_tick = 2 if self._sw_every_sync else 1     # feedback frames per drive per tick
        self._sw_seen = [False] * n                         # a TPDO2 arrived since configure()
        self._pending = 0
        self._in_tick = False
        self._tmp = np.zeros(n)
        self.statusword = np.zeros(n, dtype=np.uint16)    # 0x6041 per drive: the last one received
        self._hold_permille = np.zeros(n)     # torque sent while enable() steps the drives (‰ of 0x6076)
        self._cw = [int(c.Cw.DISABLE_VOLTAGE)] * n
        # Preallocated outgoing frames, mutated in place each tick.
        self._rpdo = [can.Message(arbitration_id=c.RPDO1_BASE + x.node_id, data=bytearray(4),
                                  is_extended_id=False) for x in d]
        # SYNC with the CiA 301 counter (0x1019 = OVERFLOW, written by configure()); mutated in place.
        self._sync_msg = can.Message(arbitration_id=c.SYNC_ID, data=bytearray(1), is_extended_id=False)
        self.sync_counter = 0                   # counter of the last SYNC sent (0: none since configure)
        self._hb_msg = can.Message(arbitration_id=c.HEARTBEAT_BASE + bus_cfg.master_node_id,
                                   data=bytes([c.NmtState.OPERATIONAL]), is_extended_id=False)
        self._hb_period_ns = bus_cfg.heartbeat_producer_ms * 1_000_000
        self._hb_next_ns = 0
        self._hb_lock = threading.Lock()
        self._hb_idle = threading.Event()       # set: outside the cyclic loop, the thread heartbeats
        self._hb_quit = threading.Event()
        self._hb_thread: threading.Thread | None = None
        self._drive_bus: list[can.BusABC] = []
        self._rpdo_groups: list[tuple[can.BusABC, list[can.Message]]] = []
        self._tables: dict[can.BusABC, dict[int, tuple[int, int]]] = {}
        self._done = self._pdo_done
        self._sdo_inbox: list[bytes | None] = [None] * n
        self._nmt_state = [-1] * n              # last heartbeat state per drive (-1: none yet)
        # each drive's heartbeat, consumed with the drives' own consumer time (0x1016 semantics)
        self.heartbeats = HeartbeatConsumer(n, bus_cfg.heartbeat_consumer_ms)
        self._last_emcy = [(-1, 0)] * n         # (code, error register) of each drive's last EMCY

    # ------------------------------------------------------------------ bus load
    @classmethod
    def tick_frames(cls, bus_cfg: BusConfig, channel: str) -> list[FrameSpec]:
        """SYNC (1 B: the counter), then per drive on ``channel``: TPDO1 (8 B), RPDO1 (4 B) [, TPDO2 (2 B) if every_sync]."""
        out = [FrameSpec(c.SYNC_ID, 1)]
        for d in bus_cfg.drives:
            if d.channel == channel:
                out.append(FrameSpec(c.TPDO1_BASE + d.node_id, c.TPDO1.size))
                if cia402_options(bus_cfg).statusword == "every_sync":
                    out.append(FrameSpec(c.TPDO2_BASE + d.node_id, c.TPDO2.size))
                out.append(FrameSpec(c.RPDO1_BASE + d.node_id, c.RPDO1.size))
        return out

    @classmethod
    def event_frames(cls, bus_cfg: BusConfig, channel: str) -> list[tuple[FrameSpec, str]]:
        """With ``statusword: on_change``: TPDO2 (2 B) per drive, on a statusword change, inhibit time apart."""
        if cia402_options(bus_cfg).statusword == "every_sync":
            return []
        why = f"statusword on change, inhibit {cia402_options(bus_cfg).statusword_inhibit_ms:g} ms"
        return [(FrameSpec(c.TPDO2_BASE + d.node_id, c.TPDO2.size), why)
                for d in bus_cfg.drives if d.channel == channel]

    # ------------------------------------------------------------------ life cycle
    def open(self) -> None:
        """[non-RT] Open the buses and build the receive tables (identifier -> what and which joint)."""
        # Compile (or load) the per-tick kernels before any timing starts: a first compile takes
        # seconds (tens in a slow guest), holding the interpreter while heartbeats go unanswered.
        K.warm_up()
        super().open()
        self._tables = {b: {} for b in self._bus_list}
        for b in self._bus_list:
            t = self._tables[b]
            for own in (c.NMT_ID, c.SYNC_ID, c.HEARTBEAT_BASE + self.cfg.master_node_id):
                t[own] = (_OWN, -1)
        self._drive_bus = []
        for j, d in enumerate(self.cfg.drives):
            b = self.buses[d.channel]
            self._drive_bus.append(b)
            n = d.node_id
            self._tables[b].update({
                c.TPDO1_BASE + n: (_TPDO1, j), c.TPDO2_BASE + n: (_TPDO2, j), c.EMCY_BASE + n: (_EMCY, j),
                c.HEARTBEAT_BASE + n: (_HEARTBEAT, j), c.SDO_TX_BASE + n: (_SDO, j),
                c.RPDO1_BASE + n: (_OWN, j), c.SDO_RX_BASE + n: (_OWN, j),
            })
        # Per bus, its drives' RPDO1s: sent as one batch where the bus can (one wake-up of the drives).
        self._rpdo_groups = [(b, [m for m, db in zip(self._rpdo, self._drive_bus) if db is b])
                             for b in self._bus_list]
        # The master's heartbeat from now on: start-up (SDO set-up, enable, brake release) can pause
        # between SYNCs for longer than the drives' consumer time.
        self._hb_quit.clear()
        self._hb_idle.set()
        self._hb_thread = threading.Thread(target=self._heartbeat_thread, name="stoftsmc-heartbeat", daemon=True)
        self._hb_thread.start()

    def close(self) -> None:
        """[non-RT] Stop the heartbeat thread, then as :meth:`DriveMasterBase.close`."""
        self._hb_quit.set()
        self._hb_idle.set()
        if self._hb_thread is not None:
            self._hb_thread.join(timeout=1.0)
            self._hb_thread = None
        super().close()

    def set_cyclic(self, on: bool) -> None:
        """[non-RT] In the cyclic loop sync() produces the heartbeat; outside it, the heartbeat thread."""
        if on:
            self._hb_idle.clear()
        else:
            self._hb_idle.set()

    def _heartbeat_thread(self) -> None:
        while True:
            self._hb_idle.wait()                # blocked for the whole cyclic loop
            if self._hb_quit.is_set():
                return
            try:
                self._heartbeat_if_due(time.monotonic_ns())
            except DriveError as exc:           # the bus went away; close() follows
                log.debug("heartbeat thread: %s", exc)
                return
            self._hb_quit.wait(max(0.0, (self._hb_next_ns - time.monotonic_ns()) * 1e-9))

    def _heartbeat_if_due(self, now: int) -> None:
        """[RT-safe] The master's heartbeat (0x700 + master_node_id) on every channel, once per producer time."""
        with self._hb_lock:
            if now < self._hb_next_ns:
                return
            self._hb_next_ns = max(self._hb_next_ns + self._hb_period_ns, now)
        for b in self._bus_list:
            self._send(b, self._hb_msg)

    def _goodbye(self) -> None:
        # Reset communication: drives drop back to their default (no heartbeat consumer), so a
        # clean exit does not end in a heartbeat-loss fault.
        self.heartbeats.stop()
        for j, _d in enumerate(self.cfg.drives):
            self._nmt(j, c.NmtCommand.RESET_COMMUNICATION)

    def _need_open(self) -> None:
        if not self.buses:
            raise DriveError("drive master: not open (call open() first)")

    # ------------------------------------------------------------------ frame decoding [RT]
    def _on_frame(self, bus: can.BusABC, msg: can.Message) -> None:
        fb = self.feedback
        if msg.is_error_frame:
            fb.counters.error_frames += 1
            return
        entry = None if (msg.is_extended_id or msg.is_remote_frame) else self._tables[bus].get(msg.arbitration_id)
        if entry is None:
            fb.counters.unknown_id += 1
            return
        kind, j = entry
        data = msg.data
        if kind == _TPDO1:
            if len(data) != 8:
                fb.counters.bad_dlc += 1
            elif not self._in_tick:
                fb.counters.late += 1
            elif self._got1[j]:
                fb.counters.duplicate += 1
                assert fb.duplicate is not None                   # Feedback.__post_init__ sets it
                fb.duplicate[j] = True
            else:
                pos, vel = c.TPDO1.unpack(data)
                self._pos[j] = pos
                self._vel[j] = vel
                self._got1[j] = True
                self._pending -= 1
        elif kind == _TPDO2:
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
        elif kind == _EMCY:
            e = emcy_mod.decode(bytes(data))
            if e is None:
                fb.counters.bad_dlc += 1
            else:
                code, register = e[0], e[1]
                fb.events.add(j, EventKind.RESET if code == 0 else EventKind.FAULT, code, register)
                self._last_emcy[j] = (code, register)
        elif kind == _HEARTBEAT:
            if len(data) != 1:
                fb.counters.bad_dlc += 1
            else:
                state = data[0] & 0x7F
                self.heartbeats.on_heartbeat(j, state, time.monotonic_ns())
                if state != self._nmt_state[j]:
                    self._nmt_state[j] = state
                    fb.events.add(j, EventKind.HEARTBEAT, state)
        elif kind == _SDO:
            if len(data) != 8:
                fb.counters.bad_dlc += 1
            else:
                self._sdo_inbox[j] = bytes(data)

    def _pdo_done(self) -> bool:
        return self._pending <= 0

    def _tick_complete(self) -> bool:
        return self._done()

    # ------------------------------------------------------------------ per tick [RT]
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
        self._poll(0, until_done=False)
        for j in range(self.n):
            self._got1[j] = False
            self._got2[j] = False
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
        ``statusword: every_sync``: TPDO1 or TPDO2); its q/v then keep the last
        values received. ``fb.enabled``/``fb.fault`` follow the last TPDO2 received.
        """
        self._poll(deadline_ns, until_done=True)
        if not self._sw_every_sync:
            self._poll(0, until_done=False)      # statusword events already queued behind the TPDO1s
        self._in_tick = False
        fb = self.feedback
        got1, got2 = self._got1, self._got2
        if self._sw_every_sync:
            for j in range(self.n):
                fb.missing[j] = not (got1[j] and got2[j])
        else:
            for j in range(self.n):
                fb.missing[j] = not got1[j]
        K.decode(self._pos, self._vel, self._offset, self._k_pos, self.statusword, fb.q, fb.v, fb.enabled, fb.fault)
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

    # ------------------------------------------------------------------ set-up [non-RT]
    def _nmt(self, j: int, cmd: c.NmtCommand) -> None:
        d = self.cfg.drives[j]
        self._send(self._drive_bus[j], can.Message(arbitration_id=c.NMT_ID, data=c.NMT.pack(cmd, d.node_id),
                                                   is_extended_id=False))

    def configure(self) -> None:
        """[non-RT] NMT pre-operational, check 0x1000, write :func:`vendor_writes` then
        :func:`setup_writes` (canopen's SDO client, :mod:`stoftsmc_drivers.cia402.od_client`), NMT start.

        All drives are configured concurrently (one outstanding SDO per drive). Raises
        ConfigError for a vendor write the drive's EDS/DCF refuses (before any frame), else
        DriveError naming the joint, node, object and abort code.
        """
        from .od_client import SetupSession

        self._need_open()
        sync = sync_writes(self.h, cia402_options(self.cfg).sync_window_ms)   # 0x1006/0x1019/0x1007, CiA 301 order
        plans: list[list[SdoWrite | ObjectWrite]] = [[*vendor_writes(d, self.cfg), *setup_writes(d, self.cfg), *sync]
                                                     for d in self.cfg.drives]
        for j in range(self.n):
            self._sw_seen[j] = False    # re-mapped below; each drive sends TPDO2 on NMT start
        for j in range(self.n):
            self._nmt(j, c.NmtCommand.PRE_OPERATIONAL)
        SetupSession(self, self.cfg.sdo_timeout, _SDO_ATTEMPTS).run(lambda j, client: self._set_up(j, client, plans[j]))
        self.sync_counter = 0          # the counter restarts at 1 with the first SYNC after set-up
        for j in range(self.n):
            self._nmt(j, c.NmtCommand.START)
        self.heartbeats.start(time.monotonic_ns())   # the master's consumer times each drive from NMT start
        # A drive's consumer watches from the first heartbeat it receives: send one now, not up to a
        # producer time later (a start-up that then stops would never be noticed by the drives).
        with self._hb_lock:
            self._hb_next_ns = 0
        self._heartbeat_if_due(time.monotonic_ns())

    def _set_up(self, j: int, client: Any, plan: list[SdoWrite | ObjectWrite]) -> None:
        """One drive's set-up on its own thread: device type, then every write of ``plan`` in order."""
        from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

        what = "read of 0x1000 device type"
        try:
            raw = client.upload(c.OD_DEVICE_TYPE, 0)
            dtype = int.from_bytes(raw.ljust(4, b"\0")[:4], "little")
            if dtype & 0xFFFF != c.PROFILE_402:
                raise DriveError(f"{self._where[j]}: device type 0x{dtype:08X} is not a CiA 402 drive "
                                 f"(expected profile 0x0192 in 0x1000)")
            for w in plan:
                what = f"write {w}"
                client.download(w.index, w.sub, w.data)
        except SdoAbortedError as exc:
            raise DriveError(f"{self._where[j]}: {what} refused: {sdo.abort_text(exc.code)}") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"{self._where[j]}: no SDO response to {what} within "
                             f"{_SDO_ATTEMPTS} x {self.cfg.sdo_timeout:g} s ({exc})") from None

    # ------------------------------------------------------------------ power state machine [non-RT]
    def _drive_states(self, target: c.State, accept: tuple[c.State, ...], timeout: float, verb: str,
                      reset_faults: bool = True) -> None:
        fb = self.feedback
        t_end = time.monotonic() + timeout
        poll_ns = int(max(10 * self.h, _CONTROL_POLL_S) * 1e9)
        while True:
            self.sync()
            self.collect(time.monotonic_ns() + poll_ns)
            states = [None if fb.missing[j] or not self._sw_seen[j] else c.state_of(int(self.statusword[j]))
                      for j in range(self.n)]
            if all(s in accept for s in states):
                return
            enabling = target == c.State.OPERATION_ENABLED
            for j in range(self.n):
                assert fb.alive is not None                   # Feedback.__post_init__ sets it
                if enabling and not fb.alive[j]:
                    raise DriveError(f"{verb}: {self._where[j]}: {self.heartbeats.describe(j)}")
                if enabling and not reset_faults and states[j] in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE):
                    raise FaultLatched(f"{self._describe(j, states[j])}: faults latch, not reset without "
                                       f"--reset-faults")
            if time.monotonic() > t_end:
                j = next(j for j, s in enumerate(states) if s not in accept)
                raise DriveError(f"{verb}: {self._describe(j, states[j])}")
            for j, s in enumerate(states):
                # no statusword yet (state None): the first step (shutdown) changes the state, so the drive sends one
                if not fb.missing[j]:
                    self._cw[j] = c.next_controlword(s, self._cw[j], target)
                    if not reset_faults and s in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE):
                        self._cw[j] = c.Cw.DISABLE_VOLTAGE    # no fault-reset edge unless asked
            self._send_rpdos(self._hold_permille)

    def _describe(self, j: int, state: c.State | None) -> str:
        if state is None and self.feedback.missing[j]:
            what = "TPDO1/TPDO2" if self._sw_every_sync else "TPDO1"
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

    def enable(self, timeout: float = 2.0, *, reset_faults: bool = False, hold: np.ndarray | None = None) -> None:
        """[non-RT] Step every drive to Operation Enabled, commanding ``hold`` (N·m, (n,); default zero).

        Faults latch: a drive in Fault raises :class:`FaultLatched` (naming it and
        its last EMCY) unless ``reset_faults``, which sends the fault-reset edge.
        ``hold`` is the torque the drives apply from the moment they are enabled,
        before their automatic brake control releases the brake (the pose's
        gravity torque, so the arm does not drop). Runs SYNC/RPDO rounds; raises
        DriveError naming the first drive not there after ``timeout`` s, with its
        state, statusword and last EMCY, or a drive whose heartbeat is lost.
        """
        self._need_open()
        if hold is None:
            self._hold_permille[:] = 0.0
        else:
            self._to_permille(np.asarray(hold, dtype=np.float64), self._hold_permille)
        try:
            self._drive_states(c.State.OPERATION_ENABLED, (c.State.OPERATION_ENABLED,), timeout, "enable",
                               reset_faults)
        finally:
            self._hold_permille[:] = 0.0
        for j in range(self.n):
            self._cw[j] = c.Cw.ENABLE_OPERATION

    def disable(self, timeout: float = 2.0) -> None:
        """[non-RT] Disable voltage on every drive until each reports Switch On Disabled (or Fault)."""
        self._need_open()
        for j in range(self.n):
            self._cw[j] = c.Cw.DISABLE_VOLTAGE
        self._drive_states(c.State.SWITCH_ON_DISABLED,
                           (c.State.SWITCH_ON_DISABLED, c.State.NOT_READY_TO_SWITCH_ON, c.State.FAULT),
                           timeout, "disable", reset_faults=False)
