"""``stoftsmc simdrive``: act as every configured CiA 402 drive, with the simulated arm behind them.

The verb: options, fault-injection parsing and the process around
:class:`~stoftsmc_drivers.sim.drive.SimDrive` (the drives and the lockstep plant live there).
"""

from __future__ import annotations

import argparse
import gc
import importlib
import logging
import re

import numpy as np

from stoftsmc_base.errors import ConfigError, InputError
from stoftsmc_drivers.sim.drive import DEFAULT_EMCY, Injections, SimDrive

from ..config import CASES, Config, load_config
from ..loop import setup_realtime

log = logging.getLogger(__name__)

_SPEC = re.compile(r"^(?P<ch>[^:@]+):(?P<node>\d+)@(?P<tick>\d+)(?:=(?P<code>0x[0-9a-fA-F]+|\d+))?$")


def parse_node_at(text: str, option: str, cfg: Config, with_code: bool = False):
    m = _SPEC.match(text)
    if not m or (m.group("code") and not with_code):
        form = "CHANNEL:NODE@TICK" + ("[=CODE]" if with_code else "")
        raise InputError(f"{option}: expected {form} (e.g. can0:2@500), got {text!r}")
    key = (m.group("ch"), int(m.group("node")))
    if not any((d.channel, d.node_id) == key for d in cfg.bus.drives):
        raise InputError(f"{option}: no drive {key[1]} on channel {key[0]!r} in the config")
    code = int(m.group("code"), 0) if m.group("code") else DEFAULT_EMCY
    if not 0 <= code <= 0xFFFF:
        raise InputError(f"{option}: EMCY code must fit 16 bits, got {m.group('code')}")
    return key, int(m.group("tick")), code


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.epilog = ("NODE is CHANNEL:NODE_ID as in the config (e.g. can0:2); TICK counts the master's "
                "SYNCs from 0. Injection options may be repeated.")
    p.add_argument("--config", required=True, help="YAML config with a bus section")
    p.add_argument("--case", choices=CASES, default="I", help="simulated case behind the drives (default I)")
    p.add_argument("--plant", default="stoftsmc_daemon.plant:Plant", metavar="MODULE:CLASS",
                   help="plant class with from_config(cfg, case=...); for tests (default %(default)s)")
    p.add_argument("--inject-emcy", action="append", default=[], metavar="NODE@TICK[=CODE]",
                   help="drive faults at TICK: EMCY CODE (default 0x2310 over-current), state Fault")
    p.add_argument("--silence", action="append", default=[], metavar="NODE@TICK",
                   help="drive goes silent from TICK on (no TPDO, SDO, EMCY or heartbeat), as if unplugged")
    p.add_argument("--drop", action="append", default=[], metavar="NODE@TICK", help="drive skips its synchronous TPDOs at TICK")
    p.add_argument("--duplicate", action="append", default=[], metavar="NODE@TICK",
                   help="drive sends its synchronous TPDOs twice at TICK")
    p.add_argument("--garbage", action="append", default=[], metavar="NODE@TICK",
                   help="at TICK the drive also sends a wrong-length TPDO1 and a frame with unknown id 0x7F0")
    p.add_argument("--heartbeat-stop", action="append", default=[], metavar="NODE@TICK",
                   help="drive stops its heartbeat at TICK (0x1017 = 0); its PDOs go on")
    p.add_argument("--twin", action="append", default=[], metavar="NODE@TICK",
                   help="from TICK a second device with the same node id answers every SYNC too "
                        "(its TPDO1 1000 counts off)")
    p.add_argument("--plant-nan", type=int, metavar="TICK",
                   help="the plant's torque is NaN at TICK: its state turns non-finite, the drives report "
                        "a sensor fault (EMCY 0x7300) and keep their last position")
    p.add_argument("--exit-at", type=int, metavar="TICK", help="exit at TICK without a word (exit code 3)")
    p.add_argument("--duration", type=float, metavar="S", help="exit 0 after S seconds of wall clock")
    p.add_argument("--rt-priority", type=int, default=40, metavar="P",
                   help="SCHED_FIFO priority, below the daemon's 50; 0 = normal (default %(default)s; "
                        "refused without CAP_SYS_NICE: a warning, then normal priority)")
    p.add_argument("--once", action="store_true",
                   help="exit 0 when the master sends NMT reset (node or communication) after NMT start")


def _load_plant(spec: str, cfg: Config, case: str):
    module, _, name = spec.partition(":")
    try:
        cls = getattr(importlib.import_module(module), name or "Plant")
    except (ImportError, AttributeError) as exc:
        raise InputError(f"--plant: cannot load {spec!r}: {exc}") from None
    plant = cls.from_config(cfg, case=case)
    q0 = np.array(cfg.robot.initial_position, dtype=float)
    # Warm up (JIT compilation, first-call caches) before "ready", so the first SYNCs are
    # not answered seconds late; then start from q0 as configured.
    plant.reset(q0)
    plant.step(np.zeros(len(q0)))
    plant.measure()
    plant.reset(q0)
    return plant


def injections_from_args(args: argparse.Namespace, cfg: Config) -> Injections:
    """The fault-injection options as an :class:`Injections` (InputError names a bad option)."""
    inj = Injections(exit_at=args.exit_at, plant_nan=args.plant_nan)
    for text in args.inject_emcy:
        key, tick, code = parse_node_at(text, "--inject-emcy", cfg, with_code=True)
        inj.emcy.setdefault(tick, []).append((key, code))
    for opt, table in (("--silence", inj.silence), ("--drop", inj.drop), ("--duplicate", inj.duplicate),
                       ("--garbage", inj.garbage), ("--heartbeat-stop", inj.heartbeat_stop),
                       ("--twin", inj.twin)):
        for text in getattr(args, opt[2:].replace("-", "_")):
            key, tick, _ = parse_node_at(text, opt, cfg)
            table.setdefault(tick, []).append(key)
    return inj


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if cfg.bus is None:
        raise ConfigError(f"{args.config}: bus: simdrive needs a bus section")
    inj = injections_from_args(args, cfg)
    plant = _load_plant(args.plant, cfg, args.case)
    sim = SimDrive(cfg.bus, cfg.h, plant, inj)
    sim.open()
    # The drives stand for hardware that answers a SYNC within microseconds; at normal priority a
    # loaded host delays the answer past the daemon's feedback deadline (stale ticks).
    for w in setup_realtime(args.rt_priority, lock_memory=False):
        log.warning("simdrive: warning: %s", w)
    # Its start-up objects (pinocchio, numba, the config) to the permanent generation: the
    # collector, left on for what each SYNC allocates, then never walks them (a full pass: ms).
    gc.collect()
    gc.freeze()
    try:
        # stdout carries only this line: the demo and the tests wait for it
        print(f"simdrive: ready on {','.join(sim.buses)} ({cfg.bus.interface})", flush=True)
        code = sim.run(duration=args.duration, once=args.once)
    finally:
        rejected = sum((sum(n.rejected.values()) for n in sim.nodes), 0)
        log.info("simdrive: %d ticks, %d frames rejected by drives, %d unknown frames, %d SYNCs answered only "
                 "by a newer one (found queued behind it)", sim.tick + 1, rejected, sim.unknown, sim.superseded)
        sim.close()
    return code
