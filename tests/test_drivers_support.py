"""Shared helpers for the driver tests: configs on a chosen bus, simdrive in a thread or a process.

Holds no tests itself.
"""

from __future__ import annotations

import copy
import itertools
import os
import subprocess
import sys
import threading
from pathlib import Path

import yaml

from stoftsmc_daemon.config import Config, parse_config

REPO = Path(__file__).resolve().parent.parent
_BASE = yaml.safe_load((REPO / "config" / "ur5.yaml").read_text())
_groups = itertools.count(40 + os.getpid() % 150)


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
    k = next(_groups)
    return f"239.74.{k}.2", f"239.74.{k}.3"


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
        from stoftsmc_drivers.simdrive import SimDrive
        from tests.test_drivers_stubplant import StubPlant

        self.plant = StubPlant.from_config(cfg)
        self.plant.reset(cfg.robot.initial_position)
        self.sim = SimDrive(cfg, self.plant, injections, log=lambda s: None)
        self.sim.open()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.sim.run, kwargs={"stop": self._stop}, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.sim.close()


class ProcessSim:
    """``stoftsmc simdrive`` as its own process with the stand-in plant; waits for its ready line."""

    def __init__(self, config_path: Path, *options: str, timeout: float = 30.0):  # noqa: ARG002 - readline blocks
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stoftsmc_daemon.cli", "simdrive", "--config", str(config_path),
             "--plant", "tests.test_drivers_stubplant:StubPlant", "--once", *options],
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

    from stoftsmc_drivers.simdrive import add_arguments, injections_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    return injections_from_args(p.parse_args(["--config", "x", *options]), cfg)
