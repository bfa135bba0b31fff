"""Shared helpers for the driver tests: configs on a chosen bus, the far side in a thread or a process.

The back-to-back suites (tests/helpers/contract_suite.py, tests/test_drivers_bus.py and
their vcan twins) run once per :data:`TRANSPORTS` entry × :data:`FAR_SIDES` entry; adding a
python-can interface to them is one line in :data:`TRANSPORTS`. Holds no tests itself.
"""

from __future__ import annotations

import copy
import itertools
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from stoftsmc_daemon.config import Config, parse_config

REPO = Path(__file__).resolve().parents[2]
_BASE = yaml.safe_load((REPO / "config" / "ur5.yaml").read_text())
_groups = itertools.count(1)


def drives_section() -> list[dict]:
    """The lead's default: three drives per channel, node ids 1-3, wrists smaller."""
    out = []
    for i in range(6):
        wrist = i >= 3
        out.append({"channel": "can0" if i < 3 else "can1", "node_id": i % 3 + 1, "gear_ratio": 101,
                    "torque_constant": 0.05 if wrist else 0.11, "efficiency": 0.9,
                    "rated_torque": 0.1 if wrist else 0.5, "current_limit": 8.0 if wrist else 20.0})
    return out


def unique_groups() -> tuple[str, str]:
    """Two multicast groups no other test run of this process uses."""
    # Third octet from the pid, fourth from a counter: two test processes running at once (other
    # sessions on this host) share groups only if their pids agree modulo 256.
    k = 2 * (next(_groups) % 127 + 1)
    return f"239.74.{os.getpid() % 256}.{k}", f"239.74.{os.getpid() % 256}.{k + 1}"


def unique_channels(interface: str = "localcan") -> tuple[str, str]:
    """Two channels of ``interface`` no other test (of this or another process) uses."""
    if interface == "udp_multicast":
        return unique_groups()
    k = next(_groups)
    return f"drv{os.getpid()}-{k}-0", f"drv{os.getpid()}-{k}-1"


def config_dict(interface: str, channels: tuple[str, str], **bus) -> dict:
    d = copy.deepcopy(_BASE)
    d["bus"] = {"interface": interface,
                "channels": {"can0": {"channel": channels[0], "bitrate": 1_000_000},
                             "can1": {"channel": channels[1], "bitrate": 1_000_000}},
                "drives": drives_section(), **bus}
    return d


def make_config(interface: str, channels: tuple[str, str], **bus) -> Config:
    return parse_config(config_dict(interface, channels, **bus))


def write_config(path: Path, interface: str, channels: tuple[str, str], **bus) -> Path:
    path.write_text(yaml.safe_dump(config_dict(interface, channels, **bus)))
    return path


class ThreadSim:
    """SimDrive with the stand-in plant in a thread (python-can ``virtual`` needs one process)."""

    def __init__(self, cfg: Config, injections=None):
        from stoftsmc_drivers.sim.drive import SimDrive
        from tests.stub_plant import StubPlant

        self.plant = StubPlant.from_config(cfg)
        self.plant.reset(cfg.robot.initial_position)
        self.sim = SimDrive(cfg.bus, cfg.h, self.plant, injections)
        self.sim.open()
        self._stop = threading.Event()
        self.code: int | None = None
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.code = self.sim.run(stop=self._stop)

    def stop(self, timeout: float = 5.0) -> tuple[int | None, str, str]:
        """Stop serving; (exit code of SimDrive.run, "", "") like :meth:`ProcessSim.stop`."""
        self._stop.set()
        self._thread.join(timeout)
        self.sim.close()
        return self.code, "", ""


class ProcessSim:
    """``stoftsmc simdrive`` as its own process with the stand-in plant; waits for its ready line."""

    def __init__(self, config_path: Path, *options: str, timeout: float = 30.0):
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stoftsmc_daemon.cli", "simdrive", "--config", str(config_path),
             "--plant", "tests.stub_plant:StubPlant", "--once", *options],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self.ready = self.proc.stdout.readline().strip()
        if not self.ready.startswith("simdrive: ready"):
            self.proc.kill()
            raise RuntimeError(f"simdrive did not start: {self.ready!r} {self.proc.stderr.read()}")

    def stop(self, timeout: float = 10.0) -> tuple[int, str, str]:
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, out, err


def injections(cfg: Config, *options: str):
    """Parse simdrive fault-injection options exactly as the CLI does."""
    import argparse

    from stoftsmc_daemon.cli.simdrive import add_arguments, injections_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    return injections_from_args(p.parse_args(["--config", "x", *options]), cfg)


# ---------------------------------------------------------------------- the suite's two axes

@dataclass(frozen=True)
class Transport:
    """A python-can interface the back-to-back suites run on."""

    interface: str
    channels: Callable[[str], tuple[str, str]]   # a fresh pair of channels; the argument is unique per test
    in_process: bool = False     # far side in a thread: python-can ``virtual`` reaches only its own process
    slow: float = 1.0            # scale of deadlines and timeouts (the QEMU guest: 10-20x slower)

    def __str__(self) -> str:
        return self.interface


# One line per transport. The vcan (socketcan) entry is made in tests/vcan, from its fixture.
TRANSPORTS = (
    Transport("virtual", lambda tag: (f"v0-{tag}", f"v1-{tag}"), in_process=True),
    Transport("localcan", lambda tag: unique_channels("localcan")),
    Transport("udp_multicast", lambda tag: unique_groups()),
)


@dataclass(frozen=True)
class FarSide:
    """A protocol's simulated drives and how to make them fail mid-run, for the contract suite.

    The option builders take the config, a joint index (0-based) and the far side's tick
    (its count of the master's ticks, from 0).
    """

    protocol: str
    thread: Callable[..., object]        # (cfg, *options) -> a running far side in this process
    process: Callable[..., object]       # (config path, *options) -> a running far side process
    silence: Callable[[Config, int, int], list[str]]
    fault: Callable[[Config, int, int, int], list[str]]   # (cfg, joint, tick, protocol code)
    crash: Callable[[int], list[str]]
    crash_code: int                      # exit code of a far side that crashed
    fault_code: int                      # a fault code this protocol's drives send
    master_lost_code: int                # what a drive reports when the master's heartbeat stops
    goodbye: str                         # the far side process's stderr after the master's close()


def _node(cfg: Config, j: int) -> str:
    d = cfg.bus.drives[j]
    return f"{d.channel}:{d.node_id}"


FAR_SIDES = (
    FarSide("cia402",
            thread=lambda cfg, *opts: ThreadSim(cfg, injections(cfg, *opts)),
            process=lambda path, *opts, **kw: ProcessSim(path, *opts, **kw),
            silence=lambda cfg, j, k: ["--silence", f"{_node(cfg, j)}@{k}"],
            fault=lambda cfg, j, k, code: ["--inject-emcy", f"{_node(cfg, j)}@{k}=0x{code:04X}"],
            crash=lambda k: ["--exit-at", str(k)], crash_code=3,
            fault_code=0x4310, master_lost_code=0x8130, goodbye="NMT reset after"),
)


class Rig:
    """A drive master (``DriveMaster`` of the far side's protocol) and the far side, on one transport."""

    DEADLINE_S = 0.5

    def __init__(self, transport: Transport, far: FarSide, tmp_path: Path, *options: str, **bus_kw):
        from stoftsmc_drivers.master import DriveMaster

        self.transport, self.far = transport, far
        self.deadline_s = self.DEADLINE_S * transport.slow
        groups = transport.channels(tmp_path.name)
        bus_kw.setdefault("heartbeat_consumer_ms", 3000)   # shared, noisy host: no spurious heartbeat loss
        bus_kw.setdefault("protocol", far.protocol)
        self.cfg = make_config(transport.interface, groups, **bus_kw)
        if transport.in_process:
            self.sim = far.thread(self.cfg, *options)
        else:
            path = write_config(tmp_path / f"bus-{next(_groups)}.yaml", transport.interface, groups, **bus_kw)
            self.sim = far.process(path, *options, timeout=30.0 * transport.slow)
        self.master = DriveMaster(self.cfg.bus, self.cfg.h)
        self.master.open()
        self._closed = None

    def tick(self, tau=None, deadline_s: float | None = None):
        """One exchange: sync, collect (deadline ``deadline_s``, default the rig's), write ``tau`` (zero)."""
        m = self.master
        m.sync()
        fb = m.collect(time.monotonic_ns() + int((self.deadline_s if deadline_s is None else deadline_s) * 1e9))
        m.write(np.zeros(m.n) if tau is None else tau)
        return fb

    def close(self):
        """Close the master, stop the far side; (exit code, stdout, stderr) of the far side. Idempotent."""
        if self._closed is None:
            self.master.close()
            self._closed = self.sim.stop()
        return self._closed
