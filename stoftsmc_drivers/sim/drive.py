"""Every configured CiA 402 drive, with the simulated arm behind them.

Runs in its own process (or a thread, for python-can ``virtual``). Each
:class:`~stoftsmc_drivers.sim.node.SimNode` answers NMT and SDO, latches RPDOs and
sends TPDOs; the plant is stepped in lockstep with the master's SYNCs, by the
periods their CiA 301 counter says (:mod:`.simclock`), so a run is deterministic
whatever the wall clock does:

  at SYNC k of the first channel to reach tick k (k ≥ 1; k from the counter, m
  periods after the last SYNC): the arm moves over the m periods since the last
  SYNC, the drives holding their torque through the m − 1 without one (the arm keeps
  moving under it, :meth:`SimDrive._hold`), each joint whose brake was closed over a
  period staying where its brake closed, at rest; nothing moves while every brake
  holds. A SYNC past a drive's window is its sync error (EMCY 0x8100, fault); every
  drive applies the RPDO it received before this SYNC (controlword -> one 402
  transition, target torque latched as the plant's setpoint, zero-order hold, 0 from
  a drive not Operation Enabled; each drive's automatic brake control,
  drivers/brake.py; a brake closing now holds its joint here). Then every drive
  samples (position, velocity and the motor encoder from ``plant.measure()``, the offline simulator's
  measurement) and
  each channel's TPDOs go out on that channel's SYNC, in arbitration order (lowest
  COB-ID first: the TPDO1s before the event-driven statusword TPDO2s of a
  state change). SYNC 0 only samples. With an actuation delay (a CSx drive's, the
  plant's ``delay`` ≥ 1) a period's motion does not depend on the setpoint latched at
  its end, so the first period is run as soon as every channel's SYNC is answered
  (:meth:`SimDrive._run_ahead`) and the next SYNC is answered without waiting for the plant.
  Several SYNCs found queued at once (this process was held off the CPU): the arm moves
  through each, only the newest is answered (:meth:`SimDrive._on_sync`).

A SYNC while every drive is in its steady cyclic state (Operation Enabled, brakes open, the
drive layer's PDO layout, nothing pending) runs in compiled kernels (:mod:`.cyclic`):
the same bits as the per-drive Python path, which handles everything else and stays the
reference (``tests/test_sim_cyclic.py``). Each joint's feedback is computed in one place
(:meth:`SimDrive._sample`). The config's ``sim.lossy`` section (or the ``stoftsmc simdrive``
options) makes the bus lossy (:mod:`.lossy`): synchronous TPDOs dropped, in bursts, sent late,
error frames.

Frames are handled in arrival order per channel; before a SYNC is handled,
everything already queued on the other channels is handled first (so an RPDO
sent just before the SYNC on another channel is not a tick late). Heartbeat
production, the heartbeat-consumer check, the inhibit time of event-driven
TPDOs and the changes held back by it run on the wall clock (a fault between
SYNCs, e.g. heartbeat loss, sends its statusword TPDO2 at once).

Not modelled: bus arbitration (beyond the send order above), timing and
bandwidth; quick-stop and fault-reaction ramps (they complete in one
SYNC, torque off at once). Drive-side effects (the CSx
actuation delay, current loop, drive velocity estimate) are the plant's
(``plant.profile: realistic``), the same code as the offline simulator's.
"""

from __future__ import annotations

import logging
import select
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, cast

import can
import numpy as np

from stoftsmc_base.errors import ConfigError

from ..bus_config import BusConfig
from ..buses import TxMessage, close_buses, fileno_or_none, open_buses, send_data_frames, send_frames
from ..cia402 import frames as c
from ..cia402.emcy import encode as emcy_encode
from ..cia402.sync_counter import OD_SYNC_OVERFLOW
from .brake import DriveBrake
from .clock import EMCY_SYNC_LENGTH, EMCY_SYNC_LOST, SyncClock, sync_lost
from .cyclic import CyclicPath
from .cyclic_kernels import all_finite, keep_if_finite
from .cyclic_kernels import warm_up as warm_up_kernels
from .lossy import ERROR_FRAME_DATA, ERROR_FRAME_ID, LossyBus, LossyConfig
from .node import ERR_REG_COMM, SimNode

DEFAULT_EMCY = 0x2310      # continuous over-current (--inject-emcy without a code)
EMCY_SENSOR = 0x7300       # sensor fault: the drive's position is not a number (--plant-nan)
TWIN_OFFSET_COUNTS = 1000  # a twin's encoder reads this far from the real drive's
EXIT_CRASH = 3             # --exit-at: leave without a word, like a crashed drive rack

log = logging.getLogger(__name__)


PAUSE_S = 0.010   # s between two SYNCs handled in the cyclic state: a pause the summary lists
_NO_FRAMES: list[tuple[int, bytes]] = []     # shared, never appended to


@dataclass

class Injections:
    """Fault injection, keyed by plant tick; node keys are (channel name, node id)."""

    emcy: dict[int, list[tuple[tuple[str, int], int]]] = field(default_factory=dict)
    silence: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    drop: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    duplicate: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    garbage: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    heartbeat_stop: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    twin: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    plant_nan: int | None = None
    exit_at: int | None = None


class SimDrive:
    """All configured drives on their channels plus the plant; see the module docstring."""

    def __init__(self, bus_cfg: BusConfig | None, h: float, plant: Any, injections: Injections | None = None,
                 lossy: LossyConfig | None = None, seed: int = 0) -> None:
        if bus_cfg is None:
            raise ConfigError("bus: simdrive needs a bus section (channels and drives)")
        self.bus_cfg = bus_cfg
        self.plant = plant
        self.inj = injections or Injections()
        inj = self.inj                          # fixed from here: the ticks any injection acts at
        self._injected_ticks = frozenset([*inj.emcy, *inj.silence, *inj.heartbeat_stop, *inj.twin, *inj.drop,
                                          *inj.duplicate, *inj.garbage,
                                          *(() if inj.plant_nan is None else (inj.plant_nan,))])
        self.nodes = [SimNode(d) for d in bus_cfg.drives]             # joint order
        self.by_channel: dict[str, dict[int, SimNode]] = {ch.name: {} for ch in bus_cfg.channels}
        for n in self.nodes:
            self.by_channel[n.cfg.channel][n.node_id] = n
        self.buses: dict[str, can.BusABC] = {}
        self.tick = -1                         # last sampled plant tick
        self.clock = SyncClock([ch.name for ch in bus_cfg.channels])   # plant tick of each SYNC
        engage, release = bus_cfg.brake.ticks(h)
        for j, n in enumerate(self.nodes):
            n.brake = DriveBrake(engage[j], release[j])
        nj = len(self.nodes)
        self.held = np.ones(nj, dtype=bool)     # joints whose brake holds them (where it closed)
        self._none_held = False                 # not held.any(), kept with it
        self._q_hold, self._qm_hold = np.zeros(nj), np.zeros(nj)
        self.unknown = 0
        self._twins: set[tuple[str, int]] = set()
        self._q_last = np.zeros(nj)             # last finite position, what a drive with a sensor fault keeps
        self._qm_last = np.zeros(nj)            # ... and of its motor encoder
        self._tpdo_cache: dict[str, list[tuple[int, bytes]]] = {ch.name: [] for ch in bus_cfg.channels}
        self._event_cache: dict[str, list[tuple[int, bytes]]] = {ch.name: [] for ch in bus_cfg.channels}
        self.superseded = 0                     # SYNC answers not sent: a newer SYNC was already queued
        # (tick, s): the last pauses over PAUSE_S between two SYNCs handled while every drive was
        # enabled on the cyclic path, and the tick that ended each: tells the master's stalls apart
        self.pauses: deque[tuple[int, float]] = deque(maxlen=8)
        self._last_sync_wall: float | None = None     # of the last SYNC handled so
        self._ahead = False                     # the plant has moved over the period after self.tick
        self._synced_channels = [ch for ch, nodes in self.by_channel.items() if nodes]
        self._plant_delay = getattr(plant, "delay", 0)    # the plant's actuation delay (ticks), fixed
        self._overflows: dict[str, int] = {}
        self._overflow_of = -1
        self._owners: dict[str, dict[int, SimNode]] = {}      # channel -> RPDO COB-ID -> its drive
        # ... those _process latches directly: (drive, its RPDO latch, the RPDO's length); the latch and
        # the mapping are replaced only with a new SimNode.generation
        self._rpdo_direct: dict[str, dict[int, tuple[SimNode, dict[int, bytes], int]]] = {}
        self._owners_of = -1                                  # ... as of SimNode.generation
        self._cyclic = CyclicPath(self.nodes, [ch.name for ch in bus_cfg.channels])
        self._tau = self._cyclic.tau                   # the setpoints (N·m), written by either path
        warm_up_kernels()
        self._started = False
        self._exit: tuple[int, str] | None = None
        self.lossy = LossyBus(lossy, nj, len(bus_cfg.channels), seed) if lossy is not None and lossy.active else None
        self._channel_index = {ch.name: i for i, ch in enumerate(bus_cfg.channels)}
        # (due, channel, frames) of sim.lossy.delay, oldest first
        self.late: deque[tuple[float, str, list[tuple[int, bytes]]]] = deque()
        self._own: dict[str, set[int]] = {ch.name: set() for ch in bus_cfg.channels}
        for n in self.nodes:
            for base in (c.TPDO1_BASE, c.TPDO2_BASE, c.TPDO3_BASE, c.TPDO4_BASE, c.EMCY_BASE,
                         c.SDO_TX_BASE, c.HEARTBEAT_BASE):
                self._own[n.cfg.channel].add(base + n.node_id)

    # ------------------------------------------------------------------ buses
    def open(self, buses: dict[str, can.BusABC] | None = None) -> None:
        if buses is None:
            assert self.bus_cfg is not None                 # __init__ refuses a config without one
            buses = open_buses(self.bus_cfg)
        self.buses = buses
        qm = getattr(self.plant, "motor_position", None)
        for j, n in enumerate(self.nodes):      # power-on: 0x6064 (0x60E4) reads the arm (at rest, brakes closed)
            n.sample(float(self.plant.q[j]), 0.0, None if qm is None else float(qm[j]))
        for name, nodes in self.by_channel.items():
            for n in nodes.values():
                self._send(name, n.bootup())

    def close(self) -> None:
        close_buses(self.buses)

    def _send(self, ch: str, frames: list[tuple[int, bytes]]) -> None:
        """``frames`` in one batch (one wake-up of the master) where the bus offers it. Only the lossy
        bus's error frame (:data:`.lossy.ERROR_FRAME_ID`) is not a data frame, and it always comes first."""
        if not frames:
            return
        try:
            if frames[0][0] == ERROR_FRAME_ID:
                send_frames(self.buses[ch], [can.Message(arbitration_id=ERROR_FRAME_ID, data=frames[0][1],
                                                         is_error_frame=True)]
                            + [TxMessage(cob, data) for cob, data in frames[1:]])
            else:
                send_data_frames(self.buses[ch], frames)
        except (can.CanError, OSError) as exc:   # a full queue on vcan: a real drive would drop too
            log.warning("simdrive: send of %s on %s failed: %s",
                        ", ".join(f"0x{cob:03X}" for cob, _ in frames), ch, exc)

    # ------------------------------------------------------------------ main loop
    def run(self, stop: threading.Event | None = None, duration: float | None = None,
            once: bool = False) -> int:
        """Serve until ``stop`` is set, ``duration`` s pass, NMT reset (``once``) or --exit-at. Returns an exit code."""
        self._once = once
        t_end = None if duration is None else time.monotonic() + duration
        names = list(self.buses)
        buses = [self.buses[n] for n in names]
        fds = [fileno_or_none(b) for b in buses]
        queues: dict[str, deque[can.Message]] = {n: deque() for n in names}
        while self._exit is None:
            now = time.monotonic()
            if (stop is not None and stop.is_set()) or (t_end is not None and now >= t_end):
                return 0
            got = False
            for name, b in zip(names, buses):
                while True:
                    msg = b.recv(0.0)
                    if msg is None:
                        break
                    queues[name].append(msg)
                    got = True
            if got:
                self._process(queues)      # a SYNC is answered first, the wall-clock duties after it
            next_event = self.duties(now)
            if got:
                continue
            wait = 0.01 if t_end is None else max(0.0, min(0.01, t_end - now))
            if next_event is not None:                      # an event held back by its inhibit time
                wait = max(0.0, min(wait, next_event - now))
            if None not in fds:
                select.select(cast("list[int]", fds), (), (), wait)
            else:
                time.sleep(min(wait, 100e-6))
        code, reason = self._exit
        log.info("simdrive: %s", reason)
        return code

    def duties(self, now: float) -> float | None:
        """The wall-clock duties, after the frames queued at ``now`` are handled: the delayed TPDOs
        due, each drive's heartbeat, its heartbeat-consumer check and its event-driven TPDOs;
        -> when the next held-back frame is due, or None."""
        next_event = self.send_late(time.monotonic())
        for node in self.nodes:
            self._send(node.cfg.channel, node.heartbeat(now) + node.check_consumer(now) + node.event_frames(now))
            if node.next_event_s is not None:
                next_event = node.next_event_s if next_event is None else min(next_event, node.next_event_s)
        return next_event

    def send_late(self, now: float) -> float | None:
        """Send the delayed TPDOs (``sim.lossy.delay``) due by ``now``; -> when the next is due, or None."""
        late = self.late
        while late and late[0][0] <= now:
            _, ch, frames = late.popleft()
            self._send(ch, frames)
        return late[0][0] if late else None

    def _process(self, queues: dict[str, deque[can.Message]]) -> None:
        """Per channel in order; a SYNC waits until the other channels' queued frames are handled."""
        sync_id, operational = c.SYNC_ID, c.NmtState.OPERATIONAL
        while any(queues.values()) and self._exit is None:
            direct = self._rpdo_owners()[1]                 # a SYNC may have reset a drive
            for name, q in queues.items():
                latch = direct[name]
                while q and (cob := q[0].arbitration_id) != sync_id:
                    msg = q.popleft()
                    to = latch.get(cob)
                    if to is None or msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
                        self._handle(name, msg)
                        direct = self._rpdo_owners()[1]      # an SDO may have remapped a PDO
                        latch = direct[name]
                        continue
                    node, rx, size = to                     # a data frame to an RPDO: what _handle does with it
                    raw = msg.data
                    if len(raw) == size and node.nmt == operational:
                        rx[cob] = bytes(raw)                # on_rpdo's usual frame, latched without the call
                    elif out := node.on_rpdo(cob, bytes(raw)):
                        self._send(name, out)
            for name, q in queues.items():
                if q and q[0].arbitration_id == sync_id:
                    data = bytes(q.popleft().data)
                    newer = False
                    for m in q:
                        if m.arbitration_id == sync_id:
                            newer = True
                            break
                    self._on_sync(name, data, newer_queued=newer)
        self._run_ahead()

    def _handle(self, ch: str, msg: can.Message) -> None:
        self._cyclic.settle()
        cob, data = msg.arbitration_id, bytes(msg.data)
        nodes = self.by_channel[ch]
        if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
            self.unknown += 1
        elif cob in self._own[ch]:
            pass                                            # our own frame, looped back (udp_multicast)
        elif c.RPDO1_BASE <= cob < c.SDO_TX_BASE and (cob & 0x7F) in nodes:     # the cyclic frame first
            node = self._rpdo_owners()[0][ch].get(cob) or nodes[cob & 0x7F]
            out = node.on_rpdo(cob, data)
            if out:
                self._send(ch, out)
        elif cob == c.NMT_ID:
            self._on_nmt(ch, data)
        elif c.SDO_RX_BASE < cob <= c.SDO_RX_BASE + 127 and (cob - c.SDO_RX_BASE) in nodes:
            self._send(ch, nodes[cob - c.SDO_RX_BASE].on_sdo(data))
        elif c.HEARTBEAT_BASE < cob <= c.HEARTBEAT_BASE + 127:
            now = time.monotonic()
            for n in nodes.values():
                n.on_master_heartbeat(cob - c.HEARTBEAT_BASE, now)
        else:
            self.unknown += 1

    def _rpdo_owners(self) -> tuple[dict[str, dict[int, SimNode]],
                                    dict[str, dict[int, tuple[SimNode, dict[int, bytes], int]]]]:
        """Per channel: RPDO COB-ID -> the first drive mapping it; and of those, the COB-IDs that
        :meth:`_handle` takes to that drive's ``on_rpdo`` (not our own, in the RPDO range, the low
        bits a node of the channel). Re-read when a drive's PDO mapping changes."""
        if self._owners_of != SimNode.generation:
            self._owners_of = SimNode.generation
            self._owners = {name: {} for name in self.by_channel}
            for name, ns in self.by_channel.items():
                for n in ns.values():
                    for rcob in n.rpdos:
                        self._owners[name].setdefault(rcob, n)
            self._rpdo_direct = {name: {cob: (n, n._rpdo_latch, n.rpdos[cob][0].size) for cob, n in owners.items()
                                        if cob not in self._own[name] and c.RPDO1_BASE <= cob < c.SDO_TX_BASE
                                        and (cob & 0x7F) in self.by_channel[name]}
                                 for name, owners in self._owners.items()}
        return self._owners, self._rpdo_direct

    def _on_nmt(self, ch: str, data: bytes) -> None:
        if len(data) != 2:
            self.unknown += 1
            return
        cmd, target = data
        now = time.monotonic()
        for n in self.by_channel[ch].values():
            if target in (0, n.node_id):
                self._send(ch, n.on_nmt(cmd, now))
        if cmd != c.NmtCommand.START:
            self.clock.restart(ch)          # set-up follows (0x1019 rewritten): the counter restarts
        if cmd == c.NmtCommand.START:
            self._started = True
        elif cmd in (c.NmtCommand.RESET_NODE, c.NmtCommand.RESET_COMMUNICATION) and self._once and self._started:
            self._exit = (0, f"NMT reset after {self.tick + 1} ticks; exiting (--once)")

    # ------------------------------------------------------------------ lockstep
    def _on_sync(self, ch: str, data: bytes, newer_queued: bool = False) -> None:
        """Step the arm to this SYNC's tick and answer it; only its events when a newer SYNC is queued.

        A real drive answers every SYNC within microseconds. This process can be held off the
        CPU by the host for milliseconds and then finds several SYNCs queued: it moves the arm
        through each (the setpoints latched in order) but answers only the newest. The older
        answers would reach the master in a later cycle, where it cannot tell them from the
        answer to its current SYNC (a TPDO carries no SYNC counter), and it would control on a
        position several periods old. Event-driven frames (a statusword change) still go out.
        """
        overflow = self._overflows[ch] if self._overflow_of == SimNode.generation else self._overflow(ch)
        k, _gap, ok = self.clock.on_sync(ch, data, overflow)
        if not ok:
            for n in self.by_channel[ch].values():
                self._send(ch, n._out(c.EMCY_BASE, emcy_encode(EMCY_SYNC_LENGTH, ERR_REG_COMM)))
        if k > self.tick:
            self._advance(k)
            if self._exit is not None:
                return
        if newer_queued and len(self._tpdo_cache[ch]) > len(self._event_cache[ch]):
            self.superseded += 1
            self._send(ch, self._event_cache[ch])
        else:
            self._send(ch, self._tpdo_cache[ch])

    def _overflow(self, ch: str) -> int:
        """The drives' 0x1019 on ``ch`` (0: no counter), as of SimNode.generation (an SDO writes it)."""
        if self._overflow_of != SimNode.generation:
            self._overflow_of = SimNode.generation
            self._overflows = {name: next(iter(ns.values())).od[(OD_SYNC_OVERFLOW, 0)].value if ns else 0
                               for name, ns in self.by_channel.items()}
        return self._overflows[ch]

    def _advance(self, k: int) -> None:
        now = time.monotonic()
        if self._last_sync_wall is not None and now - self._last_sync_wall > PAUSE_S:
            self.pauses.append((k, now - self._last_sync_wall))
        inj = self.inj
        if inj.exit_at is not None and k >= inj.exit_at:
            self._exit = (EXIT_CRASH, f"exit at tick {k} (--exit-at)")
            return
        gap = 1 if self.tick < 0 else k - self.tick
        plant = self.plant
        # The periods since the last SYNC, under the brakes as that SYNC left them; the drives held
        # their torque through those without a SYNC. The first one may have run already (_run_ahead).
        moving = self.tick >= 0 and (self._none_held or not self.held.all())
        last_done = False
        if moving:
            holds = gap - 1
            if self._ahead:
                if gap == 1:
                    last_done = True
                else:
                    plant.latch(self._tau)
                    holds -= 1
            if holds:
                self._hold(holds)
        self._ahead = False
        # every drive in its steady cyclic state: the SYNC in compiled kernels (.cyclic), same bits
        cyc = self._cyclic
        # A SYNC after a gap (the master skipped ticks) takes it too unless a drive finds its SYNC lost:
        # on the per-drive path the answer came late, the next tick overran, and the gaps went on.
        # The first SYNC takes the per-drive path: it sets where each closed brake holds its joint.
        fast = (self.tick >= 0 and (gap == 1 or not self._sync_lost(gap)) and not self._twins
                and not self._injected(k) and cyc.steady(now, True) and cyc.apply())
        self._last_sync_wall = now if fast and cyc.all_on else None
        if not fast:                                    # (the cyclic path wrote _tau)
            cyc.settle()                                # the per-drive path reads the objects as it left them
            self._apply_sync(k, gap, now)
        if moving:                                      # the last period; this SYNC's setpoint latched
            if last_done:
                plant.latch(self._tau)
            else:
                plant.step(self._tau)
                if not self._none_held:
                    plant.clamp_joints(self.held, self._q_hold, self._qm_hold)
        if not fast:
            self._brakes()
        q, v_meas, qm = self._sample()
        lossy = self.lossy
        if lossy is not None:
            lossy.draw(k)
        tpdos, events = self._tpdo_cache, self._event_cache
        if fast and cyc.sample(q, v_meas, qm, self.held):
            cyc.all_frames(tpdos, None if lossy is None else lossy.drop | lossy.delay)
            for name in events:
                events[name] = _NO_FRAMES                # the cyclic path sends no event
            if lossy is not None:
                now = time.monotonic()
                for j in np.flatnonzero(lossy.delay):
                    self.late.append((now + lossy.delay_s, self.nodes[j].cfg.channel, cyc.drive_frames(int(j))))
        else:
            for name in tpdos:
                tpdos[name] = []
                events[name] = []
            self._tpdo_frames(k, q, v_meas, qm)
        if lossy is not None:
            for name, frames in self._tpdo_cache.items():
                if lossy.error[self._channel_index[name]]:
                    frames.insert(0, (ERROR_FRAME_ID, ERROR_FRAME_DATA))   # a frame destroyed, then sent again
        self.tick = k

    def _sync_lost(self, gap: int) -> bool:
        """Some enabled drive finds a SYNC ``gap`` periods after the last one past its window."""
        return any(n.state == c.State.OPERATION_ENABLED and sync_lost(n.od, gap) for n in self.nodes)

    def _injected(self, k: int) -> bool:
        """Some fault injection acts at the SYNC of tick ``k`` (see :meth:`_due_ticks`)."""
        return not self._injected_ticks.isdisjoint(self._due_ticks(k))

    def _due_ticks(self, k: int) -> range:
        """The injection ticks the SYNC of tick ``k`` acts on: ``k`` and the ticks the master skipped since the
        last SYNC. A fault happens at a moment, and a drive reports it at the next SYNC it sees: a skipped
        tick does not make it vanish."""
        return range(self.tick + 1 if self.tick >= 0 else k, k + 1)

    def _due(self, table: dict[int, Any], k: int) -> list[Any]:
        """The injections of ``table`` that act at the SYNC of tick ``k``."""
        return [x for t in self._due_ticks(k) for x in table.get(t, ())]

    def _apply_sync(self, k: int, gap: int, now: float) -> None:
        """The per-drive path: each drive applies its RPDOs and steps its 402 machine; injections; ``_tau``."""
        inj = self.inj
        for n in self.nodes:
            if gap > 1 and n.state == c.State.OPERATION_ENABLED and sync_lost(n.od, gap):
                self._send(n.cfg.channel, n.fault(EMCY_SYNC_LOST, ERR_REG_COMM, b"SYNC"))
            self._send(n.cfg.channel, n.apply_sync(now) + n.pending_emcy_reset())
        for key, code in self._due(inj.emcy, k):
            n = self.by_channel[key[0]][key[1]]
            self._send(key[0], n.fault(code))
        for key in self._due(inj.silence, k):
            self.by_channel[key[0]][key[1]].silent = True
        for key in self._due(inj.heartbeat_stop, k):      # producer time 0x1017 = 0: PDOs go on
            self.by_channel[key[0]][key[1]].od[(c.OD_HEARTBEAT_PRODUCER, 0)].value = 0
        self._twins.update(self._due(inj.twin, k))
        for j, n in enumerate(self.nodes):
            self._tau[j] = n.joint_torque()             # 0 unless Operation Enabled
        if inj.plant_nan in self._due_ticks(k):
            self._tau[:] = np.nan                       # the simulation blows up

    def _brakes(self) -> None:
        """Each joint whose brake closed now is held where it is; closed brakes hold their joints."""
        plant = self.plant
        qm = getattr(plant, "motor_position", None)
        qm = plant.q if qm is None else qm
        for j, n in enumerate(self.nodes):
            brake = n.brake
            assert brake is not None                    # __init__ gives every node one
            if brake.closed and (not self.held[j] or self.tick < 0):
                self._q_hold[j], self._qm_hold[j] = plant.q[j], qm[j]   # the brake holds it here
            self.held[j] = brake.closed
        self._none_held = not self.held.any()
        plant.clamp_joints(self.held, self._q_hold, self._qm_hold)

    def _sample(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every joint's feedback at this SYNC, the one place it is computed: (position rad, velocity
        rad/s, the motor encoder's angle rad: 0x60E4:01).

        What the drives sample: the plant's measurement model (``plant.measure()``, the offline
        simulator's too: position actual from the encoder ``bus.cia402.feedback`` names, velocity
        actual, the motor encoder's angle ``plant.motor_measured``, or the position where a plant
        has none). Where the plant blew up the positions are NaN (an encoder's whole counts of a
        NaN angle would be a number). A position that is not a number cannot be sent: the drive
        reports a sensor fault and keeps its last finite positions (its velocity 0).
        """
        plant = self.plant
        q, v_meas = plant.measure()
        qm = getattr(plant, "motor_measured", q)
        if keep_if_finite(plant.q, q, qm, self._q_last, self._qm_last):   # the usual SYNC: all numbers
            return q, v_meas, qm
        true = plant.q
        q = np.where(np.isfinite(true), q, np.nan)
        qm = np.where(np.isfinite(true), qm, np.nan)
        if not (all_finite(q) and all_finite(qm)):
            self._cyclic.settle()
            for j, n in enumerate(self.nodes):
                if not np.isfinite(q[j]) and n.state not in (c.State.FAULT, c.State.FAULT_REACTION_ACTIVE):
                    self._send(n.cfg.channel, n.fault(EMCY_SENSOR))
            q = np.where(np.isfinite(q), q, self._q_last)
            qm = np.where(np.isfinite(qm), qm, self._qm_last)
            v_meas = np.where(np.isfinite(v_meas), v_meas, 0.0)
        self._q_last[:] = q
        self._qm_last[:] = qm
        return q, v_meas, qm

    def _tpdo_frames(self, k: int, q: np.ndarray, v_meas: np.ndarray, qm: np.ndarray) -> None:
        """The per-drive path: each drive samples and packs its TPDOs, with the injections and losses of tick ``k``."""
        self._cyclic.settle()
        inj, lossy = self.inj, self.lossy
        drop, duplicate, garbage = self._due(inj.drop, k), self._due(inj.duplicate, k), self._due(inj.garbage, k)
        now = time.monotonic()
        for j, n in enumerate(self.nodes):
            # injections act on the synchronous TPDOs; a statusword event is sent regardless
            frames = n.tpdo_frames(float(q[j]), 0.0 if self.held[j] else float(v_meas[j]), float(qm[j]))
            key = (n.cfg.channel, n.node_id)
            if key in drop:
                frames = []
            if lossy is not None and frames:
                if lossy.delay[j]:
                    self.late.append((now + lossy.delay_s, n.cfg.channel, frames))
                if lossy.drop[j] or lossy.delay[j]:
                    frames = []
            if key in duplicate:
                frames = frames + frames
            if key in self._twins and frames:
                # a second device with this node id answers the SYNC too, its own encoder a bit off
                pos, vel = c.TPDO1.unpack(frames[0][1])
                frames = frames + [(frames[0][0], c.TPDO1.pack(pos + TWIN_OFFSET_COUNTS, vel))]
            if key in garbage:
                # wrong length TPDO1, an unknown identifier, then the real frames
                frames = [(c.TPDO1_BASE + n.node_id, b"\x01\x02\x03"), (0x7F0, b"\xde\xad")] + frames
            events = n.event_frames(now)
            self._tpdo_cache[n.cfg.channel] += frames + events
            self._event_cache[n.cfg.channel] += events
        for name, frames in self._tpdo_cache.items():
            frames.sort(key=lambda f: f[0])                   # arbitration: lowest COB-ID first (stable)
            self._event_cache[name].sort(key=lambda f: f[0])

    def _hold(self, periods: int) -> None:
        """``periods`` periods without a SYNC: every drive holds the torque it applies (``_tau``).

        The timing in one place. The RPDO after SYNC k is latched and applied at
        SYNC k+1, where the plant is stepped over [k, k+1] with it: in the lockstep
        that step is the interval *before* the torque was received, so latching
        adds no delay of its own; the CSx delay (a setpoint received after SYNC k
        acts from SYNC k+1, seen in the position sampled at SYNC k+2) is the plant's
        ``actuation_delay_ticks`` (1 in the realistic profile): one tick in total,
        as in the offline simulator. Holding feeds the plant the torque it was last
        fed, so with that delay the torque acting before the gap acts through it,
        and the setpoint latched at the late SYNC acts from that SYNC on.
        """
        for _ in range(periods):
            self.plant.step(self._tau)
            if not self._none_held:
                self.plant.clamp_joints(self.held, self._q_hold, self._qm_hold)   # closed brakes hold

    def _run_ahead(self) -> None:
        """Once every channel's SYNC of this tick is answered: move the arm over the next period now.

        With an actuation delay (the plant's ``delay`` ≥ 1 ticks, a CSx drive's) that period's
        motion is the torque already latched, not the setpoint still to come
        (``plant.advance()``; the setpoint is latched at the next SYNC), so the next SYNC is
        answered without stepping the plant first: the same bits, a shorter exchange. The
        brakes are as this SYNC left them; a plant without ``delay`` (d = 0) steps at the SYNC.
        """
        if (self._ahead or self.tick < 0 or self._exit is not None or (not self._none_held and self.held.all())
                or self._plant_delay < 1):
            return
        ticks, tick = self.clock.tick, self.tick
        for ch in self._synced_channels:
            if ticks[ch] < tick:
                return
        self.plant.advance()
        if not self._none_held:
            self.plant.clamp_joints(self.held, self._q_hold, self._qm_hold)
        self._ahead = True
