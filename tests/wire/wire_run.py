"""A daemon run with its bus recorded, cut into ticks by the independent decoder (:mod:`.cia_decoder`).

Not a test module. Which frames belong to which logged record comes from the wire and the log
only: the RUN event's ``data.sync`` is the number of SYNCs the master sent before the loop, and
every tick (and the fault tick's quick stop) sends one SYNC per channel, so record ``i`` is the
(sync + i + 1)-th SYNC on each channel; the master's RPDO1s after it and before the next SYNC
are that tick's setpoints (one sender's frames arrive in its order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import cia_decoder as cia
from .capture import Capture

MASTER_ID = 0x7F        # bus.master_node_id's default (config/demo.yaml leaves it)


@dataclass
class Drive:
    """One configured drive, from the run's YAML (not from the project's scaling code)."""

    joint: int
    channel: str        # the config's channel key (can0, can1)
    node: int
    rated_torque: float     # N·m at the motor: 1000 ‰ of 0x6071
    torque_constant: float
    counts_per_rev: int
    direction: int
    offset: int
    motor_counts_per_rev: int   # 0x60E4:01's counts per joint turn (the motor encoder)


def drives_of(config: Path) -> list[Drive]:
    d = yaml.safe_load(Path(config).read_text())["bus"]
    return [Drive(j, x["channel"], x["node_id"], x["rated_torque"], x["torque_constant"],
                  x.get("counts_per_rev", 2 ** 19), x.get("direction", 1), x.get("offset_counts", 0),
                  x.get("motor_counts_per_rev", 827392))
            for j, x in enumerate(d["drives"])]


def channels_of(config: Path) -> dict[str, str]:
    return {k: v["channel"] for k, v in yaml.safe_load(Path(config).read_text())["bus"]["channels"].items()}


class WireRun:
    """The captured frames of one run (``cap``) and the run's log (``run``), cut into ticks."""

    def __init__(self, cap: Capture, run, config: Path):
        self.cap, self.run, self.drives = cap, run, drives_of(config)
        self.syncs: dict[str, list[int]] = {}          # per channel: frame index of each SYNC
        for ch, frames in cap.frames.items():
            self.syncs[ch] = [i for i, (cob, _d) in enumerate(frames) if cob == 0x080]
        run_ev = next(e for e in run.events if e["kind"] == "state" and e["data"]["state"] == "RUN")
        self.sync0 = int(run_ev["data"]["sync"])      # SYNCs before the loop's first

    def od(self, d: Drive) -> cia.NodeDictionary:
        return cia.replay_sdo(self.cap.frames[d.channel], d.node)[0]

    def tick_frames(self, ch: str, i: int) -> list[tuple[int, bytes]]:
        """The frames between record i's SYNC and the next SYNC on channel ``ch``. Only the master's own
        frames among them are surely that tick's: a listener reads each sender's frames in order, but
        two senders' in either order."""
        s = self.syncs[ch]
        k = self.sync0 + i
        end = s[k + 1] if k + 1 < len(s) else len(self.cap.frames[ch])
        return self.cap.frames[ch][s[k] + 1:end]

    def rpdo1(self, d: Drive, i: int) -> dict[int, int]:
        """Record i's RPDO1 to drive ``d`` decoded under the mapping its SDO set-up wrote ({index: value})."""
        od = self.od(d)
        cob, _objs = od.pdo("RPDO1")
        got = [data for c, data in self.tick_frames(d.channel, i) if c == cob]
        assert len(got) == 1, f"record {i}: {len(got)} RPDO1 frames to node {d.node} on {d.channel}, expected 1"
        return od.decode_pdo("RPDO1", got[0])

    def torque_nm_motor(self, d: Drive, permille: int) -> float:
        return permille * d.rated_torque / 1000.0

    def current_of(self, d: Drive, permille: int) -> float:
        """A: the current a 0x6071 value means (‰ of the rated torque, over kt)."""
        return d.direction * permille * d.rated_torque / (1000.0 * d.torque_constant)

    def position_rad(self, d: Drive, counts: int) -> float:
        return d.direction * (counts - d.offset) * (2.0 * math.pi / d.counts_per_rev)

    def motor_position_rad(self, d: Drive, counts: int) -> float:
        """0x60E4:01: the motor encoder, zero at the joint's zero."""
        return d.direction * counts * (2.0 * math.pi / d.motor_counts_per_rev)


def capture_run(tmp_path: Path, config: Path, sim_options=(), run_options=(), start_sim=None, start_daemon=None,
                finish=None):
    """Sniffers on every channel, then simdrive + daemon to completion: (code, out, err, WireRun)."""
    from tests.helpers.daemon_run import Sim, read_run
    from tests.helpers.daemon_run import finish as _finish
    from tests.helpers.daemon_run import start_daemon as _start

    with Capture(channels_of(config), tmp_path) as cap:
        sim = (start_sim or Sim)(config, *sim_options)
        try:
            code, out, err = (finish or _finish)((start_daemon or _start)(config, tmp_path / "logs", *run_options))
        finally:
            sim.stop()
    return code, out, err, WireRun(cap, read_run(code, out, err), config)


def stale(run) -> np.ndarray:
    from stoftsmc_daemon.log.schema import FLAG_STALE_FEEDBACK

    return (run.cycles["flags"] & FLAG_STALE_FEEDBACK) != 0


def assert_zero_torque_on_the_wire(w: WireRun, i: int) -> None:
    """Record ``i``'s tick put exactly one RPDO1 per drive on the bus: torque 0, controlword quick stop."""
    for d in w.drives:
        pdo = w.rpdo1(d, i)
        assert pdo[0x6071] == 0, f"record {i}: RPDO1 to joint {d.joint + 1} carries {pdo[0x6071]} ‰, expected 0"
        assert pdo[0x6040] == cia.QUICK_STOP and cia.controlword(pdo[0x6040]) == "quick stop", hex(pdo[0x6040])


def first_record_at(run, sync0: int, plant_tick: int) -> int:
    """The first record whose SYNC is the simulated drive's plant tick ``plant_tick`` or later.

    Plant ticks count SYNC-counter periods: sync0 before the loop, then sync0 + k for loop tick k.
    """
    return int(np.argmax(sync0 + run.cycles["tick"] >= plant_tick))
