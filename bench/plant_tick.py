"""Benchmark: µs per plant step by profile beside the controller's tick, and the whole
`stoftsmc sim` process (60 s, Case I) in simulated seconds per wall second, per profile.

    python bench/plant_tick.py [--config config/ur5.yaml] [--ticks 20000]

Prints its figures; asserts nothing. Quote figures measured on a shared machine as "under load".
"""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.plant import Plant

ROOT = Path(__file__).resolve().parents[1]


def per_tick(fn, n):
    t0 = time.perf_counter_ns()
    for k in range(n):
        fn(k)
    return (time.perf_counter_ns() - t0) / n / 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config" / "ur5.yaml"))
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    cfg = load_config(args.config)
    q0 = cfg.robot.initial_position
    for profile in ("ideal", "realistic"):
        pc = cfg.plant.model_copy(update=dict(profile=profile))
        plant = Plant.from_config(dataclasses.replace(cfg, plant=pc), "I")
        plant.reset(q0)
        hold = plant.model.gravity(q0).copy()
        plant.step(hold)
        plant.reset(q0)
        us = per_tick(lambda k: plant.step(hold), args.ticks)
        um = per_tick(lambda k: plant.measure(), args.ticks)
        print(f"plant {profile:<9} step {us:6.1f} us  measure {um:5.1f} us  (delay {pc.delay_ticks}, "
              f"{plant.substeps} substeps)")
    model = RobotModel.of_robot(cfg.robot)
    ctrl = Controller.from_config(cfg, model)
    ctrl.reset(q0)
    z = np.zeros(6)
    rng = np.random.default_rng(0)
    qs = q0 + rng.normal(0, 1e-3, (args.ticks, 6))
    ctrl.step(qs[0], z, q0, z, z)
    print(f"controller {cfg.controller.law} step {per_tick(lambda k: ctrl.step(qs[k], z, q0, z, z), args.ticks):6.1f} us")
    for profile in ("ideal", "realistic"):
        data = yaml.safe_load(Path(args.config).read_text())
        data.setdefault("plant", {})["profile"] = profile
        with tempfile.NamedTemporaryFile("w", suffix=".yaml", dir=Path(args.config).parent, delete=False) as f:
            yaml.safe_dump(data, f)
        try:
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "sim", "--config", f.name, "--case", "I",
                            "--duration", "60"], check=True, capture_output=True)
            wall = time.perf_counter() - t0
        finally:
            Path(f.name).unlink()
        print(f"stoftsmc sim 60 s Case I, {profile:<9}: {wall:5.2f} s wall = {60 / wall:5.1f}x real time")


if __name__ == "__main__":
    main()
