"""The simulated drive keeps time by the SYNC counter: frames in, frames out, in-process.

SimDrive runs on recording buses with the demo's realistic plant (actuation delay 1);
frames are fed exactly as the master sends them (SDO set-up, NMT start, RPDO1s, SYNCs
with the CiA 301 counter), and the assertions are on the TPDO1 / EMCY frames it sends.
"""

from __future__ import annotations

from collections import deque

import can
import numpy as np
import pytest

from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402 import sdo
from stoftsmc_drivers.cia402.sdo_setup import setup_writes
from stoftsmc_drivers.cia402.sync_counter import OD_SYNC_OVERFLOW, OVERFLOW, advance, sync_writes
from stoftsmc_drivers.sim.clock import EMCY_SYNC_LOST, SyncClock
from stoftsmc_drivers.sim.drive import Injections, SimDrive
from stoftsmc_drivers.sim.node import SimNode

CFG = load_config(packaged_config("demo.yaml"))
H = 0.001


class RecBus:
    def __init__(self):
        self.sent: list[tuple[int, bytes]] = []

    def send(self, m):
        self.sent.append((m.arbitration_id, bytes(m.data)))

    def shutdown(self):
        pass


def _msg(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


class Rig:
    """SimDrive behind recording buses, set up and enabled by the frames a master sends."""

    def __init__(self, window_ms: float = 5.0, injections: Injections | None = None):
        cfg = CFG
        assert cfg.h == H
        self.plant = Plant.from_config(cfg, "I")
        self.plant.reset(np.array(cfg.robot.initial_position, dtype=float))
        self.sim = SimDrive(cfg.bus, cfg.h, self.plant, injections)
        self.buses = {ch.name: RecBus() for ch in cfg.bus.channels}
        self.sim.open(self.buses)
        self.counter = 0
        for d in cfg.bus.drives:
            for w in setup_writes(d, cfg.bus) + sync_writes(H, window_ms):
                self.feed(d.channel, _msg(c.SDO_RX_BASE + d.node_id, sdo.download_request(w.index, w.sub, w.data)))
        for ch in self.buses:
            self.feed(ch, _msg(c.NMT_ID, bytes([c.NmtCommand.START, 0])))
        for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
            self.tick([0] * 6, cw=cw)
        assert all(n.state == c.State.OPERATION_ENABLED for n in self.sim.nodes)
        for _ in range(200):                  # the drives open their brakes after bus.brake.release_s
            if not self.sim.held.any():
                break
            self.tick([0] * 6)
        assert not self.sim.held.any()

    def feed(self, ch: str, *msgs: can.Message) -> None:
        queues = {name: deque() for name in self.buses}
        queues[ch].extend(msgs)
        self.sim._process(queues)

    def tick(self, permille, cw=c.Cw.ENABLE_OPERATION, periods: int = 1) -> dict[int, bytes]:
        """RPDO1s (torque ‰ per joint), then SYNC with the counter ``periods`` on; -> TPDO1 by COB-ID."""
        for ch in self.buses:
            self.buses[ch].sent.clear()
        for j, d in enumerate(CFG.bus.drives):
            self.feed(d.channel, _msg(c.RPDO1_BASE + d.node_id, c.RPDO1.pack(int(cw), permille[j])))
        self.counter = advance(self.counter, periods)
        for ch in self.buses:
            self.feed(ch, _msg(c.SYNC_ID, bytes([self.counter])))
        return {(ch, cob): data for ch, b in self.buses.items() for cob, data in b.sent
                if c.TPDO1_BASE < cob <= c.TPDO1_BASE + 127}

    def burst(self, setpoints) -> dict[tuple[str, int], list[bytes]]:
        """One tick per entry of ``setpoints`` (RPDO1s then SYNC), all queued before the drives run."""
        for b in self.buses.values():
            b.sent.clear()
        queues = {name: deque() for name in self.buses}
        for permille in setpoints:
            for j, d in enumerate(CFG.bus.drives):
                queues[d.channel].append(_msg(c.RPDO1_BASE + d.node_id,
                                              c.RPDO1.pack(int(c.Cw.ENABLE_OPERATION), permille[j])))
            self.counter = advance(self.counter, 1)
            for ch in self.buses:
                queues[ch].append(_msg(c.SYNC_ID, bytes([self.counter])))
        self.sim._process(queues)
        out: dict[tuple[str, int], list[bytes]] = {}
        for ch, b in self.buses.items():
            for cob, data in b.sent:
                if c.TPDO1_BASE < cob <= c.TPDO1_BASE + 127:
                    out.setdefault((ch, cob), []).append(data)
        return out

    def emcys(self) -> list[int]:
        return [int.from_bytes(data[:2], "little") for b in self.buses.values() for cob, data in b.sent
                if c.EMCY_BASE < cob <= c.EMCY_BASE + 127]


def test_counter_runs_one_to_overflow_and_gives_the_periods_between_syncs():
    seq, x = [], 0
    for p in (1, 1, 3, 236, 1, 2):
        x = advance(x, p)
        seq.append(x)
    assert seq == [1, 2, 5, 1, 2, 4]          # 5 + 236 = 241 -> wraps to 1 (counter 1..240)
    clock = SyncClock(["a"])
    ticks = [clock.on_sync("a", bytes([v]), OVERFLOW)[:2] for v in seq]
    assert ticks == [(0, 1), (1, 1), (4, 3), (240, 236), (241, 1), (243, 2)]
    assert clock.on_sync("a", b"", OVERFLOW) == (244, 1, False)   # wrong length: one period, flagged


def test_overflow_value_is_refused_while_the_cycle_period_is_set():
    node = SimNode(CFG.bus.drives[0])
    writes = {(w.index, w.sub): w for w in sync_writes(H, 5.0)}
    period = writes[(0x1006, 0)]
    assert [(w.index, w.value) for w in sync_writes(H, 5.0)] == [(0x1006, 0), (0x1019, 240), (0x1007, 5000),
                                                                 (0x1006, 1000)]
    node.on_sdo(sdo.download_request(period.index, 0, period.data))
    resp = node.on_sdo(sdo.download_request(OD_SYNC_OVERFLOW, 0, bytes([240])))
    assert resp[0][1][0] == sdo.CS_ABORT and int.from_bytes(resp[0][1][4:], "little") == 0x08000022


def test_window_beyond_the_counters_range_is_a_config_error():
    with pytest.raises(Exception, match=r"bus.cia402.sync_window_ms: expected below 239 ms"):
        sync_writes(H, 239.0)


def test_torque_after_sync_k_shows_in_the_feedback_of_sync_k_plus_2_only():
    """One tick of actuation delay in total: drive latching + plant delay do not add up to two.

    The RPDO sent after SYNC k is latched and applied at SYNC k+1 (CSx); the arm then
    moves under it until SYNC k+2, the first feedback that can show it.
    """
    a, b = Rig(), Rig()
    for _ in range(5):
        assert a.tick([100] * 6) == b.tick([100] * 6)             # the last of these is SYNC k
    fa1, fb1 = a.tick([100] * 6), b.tick([900] + [100] * 5)     # RPDO after SYNC k differs; SYNC k+1
    assert fa1 == fb1
    fa2, fb2 = a.tick([100] * 6), b.tick([100] * 6)               # SYNC k+2: the arm has felt it
    key = ("can0", c.TPDO1_BASE + 1)
    # velocity actual, the motor encoder's: the torque moves the motor first; the link behind the
    # elastic joint (position actual, the output encoder) follows through the spring, counts later
    assert fa2[key][4:] != fb2[key][4:]


def test_a_counter_jump_steps_the_plant_through_the_gap_holding_the_torque():
    gap, steady, late = Rig(), Rig(), Rig()
    for r in (gap, steady, late):
        for _ in range(5):
            r.tick([300] * 6)
    # gap: the next SYNC comes 3 periods on (2 skipped); the setpoint sent before it is 500 ‰
    out_gap = gap.tick([500] * 6, periods=3)
    # steady: every SYNC sent; the drives hold 300 ‰ through the two periods, then 500 ‰ as above
    steady.tick([300] * 6)
    steady.tick([300] * 6)
    out_steady = steady.tick([500] * 6)
    # the same positions, the same plant ticks (velocity noise is drawn per sample, so it differs)
    assert gap.plant.k == steady.plant.k
    assert {k: v[:4] for k, v in out_gap.items()} == {k: v[:4] for k, v in out_steady.items()}
    assert not gap.emcys()                                               # 3 periods: inside the 5 ms window
    # the old behaviour (one step per SYNC received) leaves the arm behind
    out_late = late.tick([500] * 6)
    assert {k: v[:4] for k, v in out_late.items()} != {k: v[:4] for k, v in out_gap.items()}


def test_same_counter_sequence_gives_the_same_bits():
    runs = []
    for _ in range(2):
        r = Rig()
        frames = [r.tick([(37 * k) % 400 - 200] * 6, periods=1 + (k % 4 == 3)) for k in range(30)]
        runs.append(frames)
    assert runs[0] == runs[1]


def test_a_sync_missing_past_the_window_is_a_sync_error_emcy_and_a_fault():
    r = Rig(window_ms=5.0)                    # window: 1 + 5 periods at h = 1 ms
    r.tick([0] * 6, periods=6)
    assert not r.emcys()
    r.tick([0] * 6, periods=7)
    assert r.emcys().count(EMCY_SYNC_LOST) == 6
    assert all(n.state in (c.State.FAULT_REACTION_ACTIVE, c.State.FAULT) for n in r.sim.nodes)


def test_syncs_found_queued_together_move_the_arm_through_each_and_only_the_newest_is_answered():
    """After a host stall: the master must not get answers to SYNCs it has already given up on."""
    stalled, steady = Rig(), Rig()
    for r in (stalled, steady):
        for _ in range(5):
            r.tick([300] * 6)
    setpoints = [[300 + 50 * i] * 6 for i in range(4)]
    for sp in setpoints[:-1]:
        steady.tick(sp)
    last = steady.tick(setpoints[-1])
    got = stalled.burst(setpoints)
    assert all(len(answers) == 1 for answers in got.values()) and len(got) == 6   # one TPDO1 per drive
    assert {key: answers[0] for key, answers in got.items()} == last            # the newest SYNC's, bit for bit
    assert stalled.plant.k == steady.plant.k and stalled.sim.superseded == 3 * 2  # 3 older SYNCs, 2 channels


@pytest.mark.parametrize("periods", [1, 3])
def test_an_injection_acts_at_its_tick_or_at_the_next_sync_after_skipped_ticks(periods):
    """A fault happens at a moment: a SYNC that comes after the master skipped its tick still finds it."""
    probe = Rig()
    at = probe.sim.tick + 4                  # the Rig's set-up leaves the plant tick where it is each time
    r = Rig(injections=Injections(emcy={at: [(("can0", 2), 0x4310)]}))
    assert r.sim.tick == probe.sim.tick
    r.tick([0] * 6)
    r.tick([0] * 6)                          # at - 2
    assert not r.emcys()
    r.tick([0] * 6, periods=periods)         # at - 1 (every SYNC sent), or at + 1 (at - 1 and at skipped)
    assert r.emcys() == ([] if periods == 1 else [0x4310])
    if periods == 1:
        r.tick([0] * 6)                      # at
        assert r.emcys() == [0x4310]
    r.tick([0] * 6)
    assert not r.emcys()                     # once
