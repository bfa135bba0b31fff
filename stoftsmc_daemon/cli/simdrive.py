"""``stoftsmc simdrive``: act as every configured CiA 402 drive, with the simulated arm behind them.

The verb: options, fault-injection parsing and the process around
:class:`~stoftsmc_drivers.sim.drive.SimDrive` (the drives and the lockstep plant live there).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib
import logging
import re
import signal
import threading

import numpy as np

from stoftsmc_base.errors import ConfigError, InputError
from stoftsmc_drivers.sim.drive import DEFAULT_EMCY, PAUSE_S, Injections, SimDrive
from stoftsmc_drivers.sim.lossy import LossyConfig, SimConfig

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
                "SYNC periods from 0 (a SYNC after ticks the master skipped counts them too; an injection "
                "of a skipped tick acts at the next SYNC). Injection options may be repeated.")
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
    lossy = p.add_argument_group("lossy bus", "what a bad bus does to the drives' synchronous TPDOs; each option "
                                 "overrides its key of the config's sim.lossy section (seeded: reproducible)")
    lossy.add_argument("--drop-probability", type=float, metavar="P",
                       help="each drive's TPDOs of a SYNC are lost with probability P (sim.lossy.drop_probability)")
    lossy.add_argument("--drop-burst", metavar="N/M",
                       help="every drive's TPDOs are lost for N consecutive SYNCs out of every M, e.g. 4/250 "
                            "(sim.lossy.burst)")
    lossy.add_argument("--delay-probability", type=float, metavar="P",
                       help="a drive's TPDOs of a SYNC go out late with probability P (sim.lossy.delay.probability)")
    lossy.add_argument("--delay-ms", type=float, metavar="MS",
                       help="how late, ms: past the master's feedback deadline (sim.lossy.delay.ms, default 1)")
    lossy.add_argument("--error-frame-probability", type=float, metavar="P",
                       help="an error frame before a channel's TPDOs with probability P per SYNC "
                            "(sim.lossy.error_frames.probability)")
    lossy.add_argument("--error-frame-every", type=int, metavar="N",
                       help="an error frame on every channel every N SYNCs (sim.lossy.error_frames.every)")
    lossy.add_argument("--lossy-seed", type=int, metavar="S", help="seed of the losses (sim.lossy.seed; default the config's seed)")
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


def _probability(value: float | None, option: str) -> float | None:
    if value is not None and not 0.0 <= value <= 1.0:
        raise InputError(f"{option}: expected a probability in [0, 1], got {value:g}")
    return value


def lossy_from_args(args: argparse.Namespace, cfg: Config) -> Config:
    """``cfg`` with the lossy-bus options over its ``sim.lossy`` section (InputError names a bad option)."""
    lossy = cfg.sim.lossy.model_dump()
    if (p := _probability(args.drop_probability, "--drop-probability")) is not None:
        lossy["drop_probability"] = p
    if args.drop_burst is not None:
        m = re.fullmatch(r"(\d+)/(\d+)", args.drop_burst.strip())
        if not m or not 1 <= int(m.group(1)) < int(m.group(2)):
            raise InputError(f"--drop-burst: expected N/M with 1 <= N < M (e.g. 4/250), got {args.drop_burst!r}")
        lossy["burst"] = {"length": int(m.group(1)), "every": int(m.group(2))}
    if (p := _probability(args.delay_probability, "--delay-probability")) is not None:
        lossy["delay"]["probability"] = p
    if args.delay_ms is not None:
        if not 0.0 < args.delay_ms <= 100.0:
            raise InputError(f"--delay-ms: expected a delay in (0, 100] ms, got {args.delay_ms:g}")
        lossy["delay"]["ms"] = args.delay_ms
    if (p := _probability(args.error_frame_probability, "--error-frame-probability")) is not None:
        lossy["error_frames"]["probability"] = p
    if args.error_frame_every is not None:
        if args.error_frame_every < 1:
            raise InputError(f"--error-frame-every: expected a number of SYNCs >= 1, got {args.error_frame_every}")
        lossy["error_frames"]["every"] = args.error_frame_every
    if args.lossy_seed is not None:
        if args.lossy_seed < 0:
            raise InputError(f"--lossy-seed: expected a seed >= 0, got {args.lossy_seed}")
        lossy["seed"] = args.lossy_seed
    return dataclasses.replace(cfg, sim=SimConfig(lossy=LossyConfig.model_validate(lossy)))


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
    cfg = lossy_from_args(args, cfg)
    plant = _load_plant(args.plant, cfg, args.case)
    sim = SimDrive(cfg.bus, cfg.h, plant, inj, lossy=cfg.sim.lossy, seed=cfg.seed)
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
        # SIGTERM (the demo's stop, a test's) ends the serving loop, so the summary below is logged
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda _sig, _frame: stop.set())
        code = sim.run(stop=stop, duration=args.duration, once=args.once)
    finally:
        rejected = sum((sum(n.rejected.values()) for n in sim.nodes), 0)
        log.info("simdrive: %d ticks, %d frames rejected by drives, %d unknown frames, %d SYNCs answered only "
                 "by a newer one (found queued behind it)", sim.tick + 1, rejected, sim.unknown, sim.superseded)
        if sim.pauses:
            log.info("simdrive: pauses of over %g ms between two SYNCs with every drive enabled (the last %d): %s",
                     PAUSE_S * 1e3, len(sim.pauses), ", ".join(f"{s * 1e3:.1f} ms before tick {k}" for k, s in sim.pauses))
        if sim.lossy is not None:
            log.info("simdrive: lossy bus: %d drive answers dropped, %d sent late, %d error frames",
                     sim.lossy.dropped, sim.lossy.delayed, sim.lossy.error_frames)
        sim.close()
    return code
