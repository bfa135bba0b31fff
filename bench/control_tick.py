"""Benchmark: µs per control tick for each law beside the pinocchio floor.

The floor is crba + nonLinearEffects + aba on the same states, measured in the
same run; the target is a tick ≤ 2× the floor. Also: simulated seconds per
wall second of the whole `stoftsmc sim` process for a 60 s Case I, both plant
integrators. Prints its figures; asserts nothing.

    python bench/control_tick.py [--config config/ur5.yaml] [--ticks 20000]
"""

from __future__ import annotations

import argparse
import gc
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

from stoftsmc_daemon.config import LAWS, load_config, load_config_data
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def states(cfg, n_ticks):
    """Realistic inputs: a Case I closed-loop run's measured states and references."""
    res = simulate(cfg, "I", law="sto-ftsmc", duration=n_ticks * cfg.h)
    rng = np.random.default_rng(0)
    v = rng.normal(0, 0.5, res.q.shape)
    q_ref = res.q_ref
    return res.q, v, q_ref, np.zeros_like(q_ref) + 0.1, np.zeros_like(q_ref) + 0.2


def timed(fn, n):
    out = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn(k)
        out[k] = clock() - t0
    return out / 1000.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "config/ur5.yaml"))
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--sim-seconds", type=float, default=60.0)
    args = ap.parse_args()
    cfg = load_config(args.config)
    q, v, qr, vr, ar = states(cfg, args.ticks)
    n = args.ticks
    model = RobotModel.of_robot(cfg.robot)
    m, d = model.model, model.data
    tau = np.ones(6)
    gc.collect()
    gc.disable()

    def floor(k):
        pin.crba(m, d, q[k])
        pin.nonLinearEffects(m, d, q[k], v[k])
        pin.aba(m, d, q[k], v[k], tau)

    rows = []
    fl = timed(floor, n)
    rows.append(("pinocchio floor (crba+nle+aba)", fl))
    for law in LAWS:
        ctrl = Controller.from_config(cfg, model, law=law)
        ctrl.reset(q[0])
        rows.append((law, timed(lambda k: ctrl.step(q[k], v[k], qr[k], vr[k], ar[k]), n)))
    gc.enable()
    floor_med = np.median(fl)
    print(f"control tick, {n} ticks each, µs (python {sys.version.split()[0]}, pin {pin.__version__})")
    print(f"| {'what':32s} | median | p99 | ratio to floor (median) |")
    print("|---|---:|---:|---:|")
    for name, t in rows:
        print(f"| {name:32s} | {np.median(t):6.2f} | {np.percentile(t, 99):6.2f} | {np.median(t) / floor_med:5.2f} |")

    print(f"\nwhole `stoftsmc sim` process, Case I, {args.sim_seconds:g} s simulated:")
    # eq. 5's discrete integrator is the rigid arm only (plant.profile: ideal); the config's profile otherwise
    ideal = Path(tempfile.mkdtemp(prefix="control-tick-")) / "ideal.yaml"
    data = load_config_data(args.config)
    data.setdefault("plant", {})["profile"] = "ideal"
    ideal.write_text(yaml.safe_dump(data))
    for integ, config, label in (("continuous", args.config, "the config's profile"),
                                 ("discrete", ideal, "profile ideal")):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "sim", "--config", config, "--case", "I",
                        "--duration", str(args.sim_seconds), "--integrator", integ],
                       check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        print(f"  {integ:10s} plant ({label}): {wall:6.2f} s wall -> {args.sim_seconds / wall:5.1f}x real time")


if __name__ == "__main__":
    main()
