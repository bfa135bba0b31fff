"""The simulated drive's lossy bus (``sim.lossy``, stoftsmc_drivers/sim/lossy.py): frames counted on the bus.

SimDrive in-process on recording buses (demo.yaml, realistic plant), set up, enabled and its
brakes open, then fed SYNCs as the master sends them; every assertion counts the frames it
sent per SYNC: which drives' TPDO1 is missing, which come late, where the error frames are.
"""

from __future__ import annotations

import argparse
import math
from collections import deque

import can
import numpy as np
import pytest

from stoftsmc_base.errors import ConfigError, InputError
from stoftsmc_daemon.cli.simdrive import add_arguments, lossy_from_args
from stoftsmc_daemon.config import load_config, packaged_config, parse_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402 import sdo
from stoftsmc_drivers.cia402.sdo_setup import setup_writes
from stoftsmc_drivers.cia402.sync_counter import advance, sync_writes
from stoftsmc_drivers.sim.drive import SimDrive
from stoftsmc_drivers.sim.lossy import ERROR_FRAME_ID

RAW = load_config(packaged_config("demo.yaml")).raw


def _cfg(lossy: dict):
    return parse_config({**RAW, "sim": {"lossy": lossy}}, "demo.yaml + sim.lossy", base_dir=None)


class RecBus:
    def __init__(self):
        self.sent: list[can.Message] = []

    def send(self, m):
        self.sent.append(m)

    def shutdown(self):
        pass


def _msg(cob, data):
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


class Rig:
    def __init__(self, cfg):
        plant = Plant.from_config(cfg, "I")
        plant.reset(np.array(cfg.robot.initial_position, dtype=float))
        self.cfg, self.sim = cfg, SimDrive(cfg.bus, cfg.h, plant, lossy=cfg.sim.lossy, seed=cfg.seed)
        self.buses = {ch.name: RecBus() for ch in cfg.bus.channels}
        self.sim.open(self.buses)
        self.counter = 0
        for d in cfg.bus.drives:
            for w in setup_writes(d, cfg.bus) + sync_writes(cfg.h, 5.0):
                self.feed(d.channel, _msg(c.SDO_RX_BASE + d.node_id, sdo.download_request(w.index, w.sub, w.data)))
        for ch in self.buses:
            self.feed(ch, _msg(c.NMT_ID, bytes([c.NmtCommand.START, 0])))
        for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
            self.tick(cw)
        while self.sim.held.any():
            self.tick()

    def feed(self, ch, *msgs):
        queues = {name: deque() for name in self.buses}
        queues[ch].extend(msgs)
        self.sim._process(queues)

    def tick(self, cw=c.Cw.ENABLE_OPERATION):
        """RPDO1s then SYNC; -> (plant tick, {joint: TPDO1s sent now}, error frames sent now per channel)."""
        for b in self.buses.values():
            b.sent.clear()
        queues = {name: deque() for name in self.buses}
        for d in self.cfg.bus.drives:
            queues[d.channel].append(_msg(c.RPDO1_BASE + d.node_id, c.RPDO1.pack(int(cw), 0)))
        self.counter = advance(self.counter, 1)
        for q in queues.values():
            q.append(_msg(c.SYNC_ID, bytes([self.counter])))
        self.sim._process(queues)
        return self.sim.tick, self.tpdo1s(), {ch: sum(m.is_error_frame for m in b.sent) for ch, b in self.buses.items()}

    def tpdo1s(self):
        out = {j: 0 for j in range(6)}
        for j, d in enumerate(self.cfg.bus.drives):
            out[j] = sum(1 for m in self.buses[d.channel].sent
                         if m.arbitration_id == c.TPDO1_BASE + d.node_id and not m.is_error_frame)
        return out


def test_bursts_drop_every_drives_tpdo1_exactly_length_syncs_of_every_period():
    rig = Rig(_cfg({"burst": {"length": 4, "every": 50}}))
    missing = []
    for _ in range(400):
        k, tp, _ = rig.tick()
        expect_lost = k % 50 >= 46
        assert set(tp.values()) == ({0} if expect_lost else {1}), k
        missing += [k] if expect_lost else []
    assert len(missing) == 4 * 8                                  # 400 consecutive SYNCs: 8 bursts of 4
    assert rig.sim.lossy.dropped == 6 * len(missing) + 6 * sum(1 for k in range(rig.sim.tick - 400 + 1)
                                                             if k % 50 >= 46)


def test_drop_probability_drops_about_p_of_the_answers_and_is_reproducible():
    p, n_ticks = 0.1, 600
    patterns = []
    for seed in (7, 7, 8):
        rig = Rig(_cfg({"drop_probability": p, "seed": seed}))
        lost = []
        for _ in range(n_ticks):
            _, tp, _ = rig.tick()
            assert set(tp.values()) <= {0, 1}
            lost.append([tp[j] == 0 for j in range(6)])
        patterns.append(np.array(lost))
    n = 6 * n_ticks
    x = int(patterns[0].sum())
    # binomial(n, p): mean n p = 360, sigma = sqrt(n p (1 - p)) = 18; 5 sigma, a false failure < 1e-6
    assert abs(x - n * p) <= 5 * math.sqrt(n * p * (1 - p))
    assert np.array_equal(patterns[0], patterns[1])               # same seed, same losses
    assert not np.array_equal(patterns[0], patterns[2])
    per_drive = patterns[0].sum(axis=0)                          # each drive independently (sigma 7.3 each)
    assert np.all(np.abs(per_drive - n_ticks * p) <= 5 * math.sqrt(n_ticks * p * (1 - p)))


def test_delayed_answers_are_sent_late_not_with_the_sync():
    rig = Rig(_cfg({"delay": {"probability": 0.3, "ms": 2.0}, "seed": 3}))
    rig.sim.send_late(float("inf"))                               # those of the start-up
    late_total = 0
    for _ in range(200):
        rig.late_before = len(rig.sim.late)
        _, tp, _ = rig.tick()
        delayed = len(rig.sim.late) - rig.late_before
        assert sum(v == 0 for v in tp.values()) == delayed       # each missing answer is waiting in the queue
        _, ch, frames = rig.sim.late[-1] if delayed else (None, None, None)
        if delayed:
            assert frames[0][0] - c.TPDO1_BASE in rig.sim.by_channel[ch]     # a drive's own TPDO1
        late_total += delayed
        for b in rig.buses.values():
            b.sent.clear()
        nxt = rig.sim.send_late(float("inf"))                      # the delay is over: all of them go out
        assert nxt is None and not rig.sim.late
        sent = sum(1 for b in rig.buses.values() for m in b.sent if c.TPDO1_BASE < m.arbitration_id <= 0x1FF)
        assert sent == delayed
    assert 0.3 * 1200 - 5 * math.sqrt(1200 * 0.21) <= late_total <= 0.3 * 1200 + 5 * math.sqrt(1200 * 0.21)


def test_a_delayed_answer_is_held_for_delay_ms():
    rig = Rig(_cfg({"delay": {"probability": 1.0, "ms": 2.0}}))
    rig.sim.send_late(float("inf"))
    rig.tick()
    due, _, _ = rig.sim.late[0]
    assert rig.sim.send_late(due - 1e-4) == due and len(rig.sim.late) == 6   # not yet
    rig.sim.send_late(due)
    assert len(rig.sim.late) == 0


def test_error_frames_every_n_syncs_on_every_channel_before_the_tpdos():
    rig = Rig(_cfg({"error_frames": {"every": 10}}))
    for _ in range(100):
        k, tp, err = rig.tick()
        assert set(err.values()) == ({1} if k % 10 == 9 else {0}), k
        assert set(tp.values()) == {1}                           # the frame it destroyed was sent again
        if k % 10 == 9:
            for b in rig.buses.values():
                first = b.sent[0]
                assert first.is_error_frame and first.arbitration_id == ERROR_FRAME_ID


def test_error_frames_with_a_probability():
    rig = Rig(_cfg({"error_frames": {"probability": 0.2}, "seed": 1}))
    total = sum(sum(rig.tick()[2].values()) for _ in range(500))
    assert abs(total - 0.2 * 1000) <= 5 * math.sqrt(1000 * 0.2 * 0.8)


@pytest.mark.parametrize("lossy, message", [
    ({"burst": {"length": 300, "every": 250}}, "sim.lossy.burst.length: expected below every (250), got 300"),
    ({"drop_probability": 1.5}, "sim.lossy.drop_probability: expected <= 1, got 1.5"),
    ({"delay": {"ms": 0}}, "sim.lossy.delay.ms: expected > 0, got 0"),
    ({"error_frames": {"every": 0}}, "sim.lossy.error_frames.every"),
    ({"drop_probabilty": 0.1}, "sim.lossy.drop_probabilty"),
])
def test_a_bad_sim_lossy_value_is_one_line_naming_the_key(lossy, message):
    with pytest.raises(ConfigError) as exc:
        _cfg(lossy)
    assert len(str(exc.value).splitlines()) == 1 and message in str(exc.value)


@pytest.mark.parametrize("argv, message", [
    (["--drop-burst", "4-250"], "--drop-burst: expected N/M with 1 <= N < M (e.g. 4/250), got '4-250'"),
    (["--drop-burst", "250/4"], "--drop-burst: expected N/M"),
    (["--drop-probability", "2"], "--drop-probability: expected a probability in [0, 1], got 2"),
    (["--delay-ms", "0"], "--delay-ms: expected a delay in (0, 100] ms, got 0"),
])
def test_a_bad_lossy_option_is_one_line_naming_it(argv, message):
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(["--config", "x", *argv])
    with pytest.raises(InputError, match="^" + message.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]")):
        lossy_from_args(args, _cfg({}))


def test_options_override_the_config_section():
    ap = argparse.ArgumentParser()
    add_arguments(ap)
    args = ap.parse_args(["--config", "x", "--drop-burst", "4/250", "--delay-probability", "0.01",
                          "--error-frame-every", "100", "--lossy-seed", "5"])
    cfg = lossy_from_args(args, _cfg({"drop_probability": 0.02}))
    lossy = cfg.sim.lossy
    assert (lossy.burst.length, lossy.burst.every, lossy.drop_probability) == (4, 250, 0.02)
    assert (lossy.delay.probability, lossy.delay.ms, lossy.error_frames.every, lossy.seed) == (0.01, 1.0, 100, 5)
