"""Every registered law on scripted bursts of stale and skipped ticks: one table row per law and burst.

The harness is tests/helpers/bursts.py (ControlTick on the in-process PlantMaster, demo.yaml's
simulated arm, Case I, burst at 1.2 s); tests/test_bursts.py asserts the same figures. Per
row, over the joints: the gain set (the harness's gain_set_for), the run's end state, the
peak |e1| from the burst on (deg) and the nominal run's over the same ticks, the worst |e1|
from 50 ticks after the burst's end over the nominal band (the test's bound: 2),
torque-saturated ticks beyond the nominal run's, rate-limited ticks, and the peak of Δτ's
spectrum above 10 Hz over the nominal's (bound: 2).
Deterministic (no wall clock): the same code gives the same table. Asserts nothing.

    python bench/burst_table.py [--law LAW ...] [--scenario "stale 8" ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # the tests package (the harness)

from stoftsmc_daemon.control.laws import LAWS
from stoftsmc_daemon.model import RobotModel
from tests.helpers import bursts as B


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--law", action="append", help="a registered law (default: all)")
    p.add_argument("--scenario", action="append", help=f"one of {', '.join(B.SCENARIOS)} (default: all)")
    args = p.parse_args(argv)
    model = RobotModel.of_robot(B.CFG.robot)
    print("| law | gains | burst | end | peak err (deg) | nominal (deg) | worst after / band | extra sat ticks "
          "| rate-limited ticks | spectrum > 10 Hz / nominal |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for law in args.law or list(LAWS):
        nominal, gains = B.run(model, law), B.gain_set_for(law)
        for sc in args.scenario or B.SCENARIOS:
            r = B.run(model, law, sc)
            if r.state != "RUN":
                print(f"| {law} | {gains} | {sc} | {r.state} at tick {r.last} | | | | | | |", flush=True)
                continue
            f = B.burst_figures(nominal, r, B.CFG.h)
            j = int(np.argmax(f["peak_err"]))
            print(f"| {law} | {gains} | {sc} | {f['state']} | {np.degrees(f['peak_err'][j]):.4f} (J{j + 1}) "
                  f"| {np.degrees(f['band'][j]):.4f} | {np.nanmax(f['worst_after']):.2f} "
                  f"| {int(f['extra_sat'].max())} | {int(f['rate'].sum())} | {np.nanmax(f['spectrum']):.2f} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
