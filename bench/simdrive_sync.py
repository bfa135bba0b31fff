"""Benchmark: the simulated drive's per-SYNC work for six drives, in-process, beside a plain Python baseline.

One SimDrive (config/demo.yaml: two channels of three drives, the realistic plant, Case I)
behind null buses, set up and enabled by the frames a master sends, brakes released. Per
tick it is fed what the master sends in one cycle: per drive an RPDO1 (controlword, a
target torque varying tick to tick), then a SYNC with the CiA 301 counter on each channel;
``SimDrive._process`` handles them as ``stoftsmc simdrive`` does (RPDOs latched, the plant
stepped, positions sampled, TPDOs encoded and sent, the next period run ahead). Figures:

- ``sync``: µs from the first frame handled to the return of ``_process`` (all of a
  tick's work, run-ahead included), median / p99 over ``--ticks`` ticks;
- ``answer``: µs from the first frame handled to the last TPDO handed to the bus
  (what the master waits for);
- ``before``: the same as ``sync``, over 240 rounds before enable (NMT operational, power off,
  brakes closed: the start-up check's rounds before enable);
- ``release``: the same as ``sync``, over the brakes-release rounds after enabling (the
  SYNCs until every brake is open, the joints held: what the daemon's start-up check
  measures the exchange on);
- ``duties``: µs of the wall-clock duties ``stoftsmc simdrive`` runs after each batch of frames
  (heartbeats, the heartbeat-consumer check, event-driven TPDOs: ``SimDrive.duties``), per tick;
- ``python``: µs of a fixed plain Python loop (``sum(range(2000))``) timed between ticks,
  so figures from a shared machine can be compared run to run.

    python bench/simdrive_sync.py [--ticks 20000] [--config config/demo.yaml]

Asserts nothing. Quote figures measured on a shared machine with the baseline beside them.
"""

from __future__ import annotations

import argparse
import gc
import time
from collections import deque
from pathlib import Path

import can
import numpy as np

from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402 import sdo
from stoftsmc_drivers.cia402.sdo_setup import setup_writes
from stoftsmc_drivers.cia402.sync_counter import advance, sync_writes
from stoftsmc_drivers.sim.drive import SimDrive

ROOT = Path(__file__).resolve().parents[1]


class NullBus:
    """Takes frames, keeps the time of the last one handed over."""

    def __init__(self) -> None:
        self.last_ns = 0
        self.frames = 0

    def send(self, m: can.Message) -> None:
        self.last_ns = time.perf_counter_ns()
        self.frames += 1

    def send_batch(self, msgs: list[can.Message]) -> None:
        self.last_ns = time.perf_counter_ns()
        self.frames += len(msgs)

    def send_data_frames(self, frames: list[tuple[int, bytes]]) -> None:   # as the built-in bus offers
        self.last_ns = time.perf_counter_ns()
        self.frames += len(frames)

    def shutdown(self) -> None:
        pass


def _msg(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def _rig(config: str) -> tuple[SimDrive, dict[str, NullBus]]:
    cfg = load_config(config)
    assert cfg.bus is not None
    plant = Plant.from_config(cfg, "I")
    q0 = np.array(cfg.robot.initial_position, dtype=float)
    plant.reset(q0)
    plant.step(np.zeros(6))           # compile / load the kernels
    plant.reset(q0)
    sim = SimDrive(cfg.bus, cfg.h, plant, lossy=cfg.sim.lossy, seed=cfg.seed)
    buses = {ch.name: NullBus() for ch in cfg.bus.channels}
    sim.open(buses)                   # type: ignore[arg-type]
    window_ms = cfg.bus.options.sync_window_ms
    for d in cfg.bus.drives:
        for w in setup_writes(d, cfg.bus) + sync_writes(cfg.h, window_ms):
            req = sdo.download_request(w.index, w.sub, w.data)
            _feed(sim, buses, {d.channel: [_msg(c.SDO_RX_BASE + d.node_id, req)]})
    for ch in buses:
        _feed(sim, buses, {ch: [_msg(c.NMT_ID, bytes([c.NmtCommand.START, 0]))]})
    return sim, buses


def _feed(sim: SimDrive, buses: dict[str, NullBus], frames: dict[str, list[can.Message]]) -> None:
    queues: dict[str, deque[can.Message]] = {name: deque() for name in buses}
    for ch, ms in frames.items():
        queues[ch].extend(ms)
    sim._process(queues)


def _cycle(sim: SimDrive, counter: int, cw: int, permille: list[int]) -> tuple[dict[str, deque[can.Message]], int]:
    queues: dict[str, deque[can.Message]] = {ch.name: deque() for ch in sim.bus_cfg.channels}
    for j, d in enumerate(sim.bus_cfg.drives):
        queues[d.channel].append(_msg(c.RPDO1_BASE + d.node_id, c.RPDO1.pack(cw, permille[j])))
    counter = advance(counter, 1)
    for q in queues.values():
        q.append(_msg(c.SYNC_ID, bytes([counter])))
    return queues, counter


def _baseline() -> None:
    sum(range(2000))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config" / "demo.yaml"))
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    sim, buses = _rig(args.config)
    counter = 0
    before = []
    for _ in range(240):                          # power off, brakes closed: the check's rounds before enable
        queues, counter = _cycle(sim, counter, int(c.Cw.DISABLE_VOLTAGE), [0] * 6)
        t0 = time.perf_counter_ns()
        sim._process(queues)
        before.append(time.perf_counter_ns() - t0)
    for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
        queues, counter = _cycle(sim, counter, int(cw), [0] * 6)
        sim._process(queues)
    release = []
    for _ in range(300):                          # the brakes open after bus.brake.release_s
        queues, counter = _cycle(sim, counter, int(c.Cw.ENABLE_OPERATION), [0] * 6)
        held = sim.held.any()
        t0 = time.perf_counter_ns()
        sim._process(queues)
        if held:
            release.append(time.perf_counter_ns() - t0)
    assert all(n.state == c.State.OPERATION_ENABLED for n in sim.nodes) and not sim.held.any()
    n = args.ticks
    sync, answer, duties, base = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    rng = np.random.default_rng(0)
    setpoints = rng.integers(-50, 50, (n, 6)).tolist()   # ‰, a small dither: the arm stays near its pose
    gc.collect()
    gc.freeze()
    for k in range(n):
        queues, counter = _cycle(sim, counter, int(c.Cw.ENABLE_OPERATION), setpoints[k])
        t0 = time.perf_counter_ns()
        sim._process(queues)
        t1 = time.perf_counter_ns()
        sync[k] = t1 - t0
        answer[k] = max(b.last_ns for b in buses.values()) - t0
        t1 = time.perf_counter_ns()
        sim.duties(time.monotonic())
        duties[k] = time.perf_counter_ns() - t1
        t2 = time.perf_counter_ns()
        _baseline()
        base[k] = time.perf_counter_ns() - t2
    assert all(n.state == c.State.OPERATION_ENABLED for n in sim.nodes), "a drive left Operation Enabled"
    frames = sum(b.frames for b in buses.values())
    print(f"simdrive per SYNC, six drives ({Path(args.config).name}, {n} ticks, {frames} frames sent):")
    print(f"  (release: {len(release)} brakes-release rounds)")
    for name, a in (("sync", sync), ("answer", answer), ("before", np.array(before)), ("release", np.array(release)),
                    ("duties", duties), ("python", base)):
        a = a / 1e3
        print(f"  {name:<7} median {np.median(a):7.1f} us  p99 {np.percentile(a, 99):7.1f} us")


if __name__ == "__main__":
    main()
