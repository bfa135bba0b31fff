#!/usr/bin/env python3
"""Deterministic small search for the ``tuned`` gain set of config/ur5.yaml.

Fairness rules (the paper's Table 1 structure):

* the STO gains L1..L4 are shared by STO-FTSMC and STO-LSMC;
* C1, C2 (and α = 2/3, eq. 30) are shared by STO-FTSMC and DEM-FTSMC;
* STO-LSMC has its own C1, chosen by the *same* criterion as FTSMC's (C1, C2):
  the lowest score of that law alone, over the same grid of C1 values.

Score of one law (lower is better), over Cases I, II, III and the six joints::

    J = Σ_cases Σ_joints (MAE + MAXE)   [deg]

with a candidate rejected (J = inf) if, in any case, it saturates on ≥ 1 % of
ticks of any joint, or its chatter (RMS of τ(k) − τ(k−1)) on any joint exceeds
``CHATTER_BUDGET`` × that joint's torque limit. Without the chatter budget the
error-only optimum of *both* laws is C1 → 1/h with 50–70 N·m RMS chatter (a
first unconstrained run showed J falling monotonically with C1 up to 700 for
FTSMC and LSMC alike), which no real drive should be asked to do; the budget
is the same for every law. Everything runs on the unmodified config (plant, noise,
cases, h): only the gains change. Same seed → same numbers.

Stages (each prints every candidate it evaluates):

1. STO gains fixed at a start point; grid over (C1, C2) for STO-FTSMC, and
   the same C1 grid for STO-LSMC — screening runs of ``--screen`` s.
2. grid over the shared STO gains (L2, L3, L4; L1 = 30 — earlier runs found
   L1 ∈ {10, 100} no better, L2 = 150 worse, for both laws) with the best
   (sets whose A of eq. 13 has spectral radius ≥ 1 at h = 1 ms or at 2 ms,
   the largest h of `stoftsmc order`, are skipped: L3, L4 are per-tick gains)
   (C1, C2) and LSMC C1 of stage 1; the STO set is chosen by FTSMC's score
   and STO-LSMC is re-scored with it (it shares it).
3. stage 1 again with the chosen STO gains.
4. full-length confirmation of the winner for all three paper laws, with the
   claims checked (MAE, MAXE per joint; chatter vs DEM; saturation < 1 %).

Usage: python scripts/tune_gains.py [--config config/ur5.yaml] [--screen 4] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time

import numpy as np

from stoftsmc_daemon.config import StoGains, load_config
from stoftsmc_daemon.control.laws.sto_ftsmc import FtsmcGains
from stoftsmc_daemon.control.laws.sto_lsmc import LsmcGains
from stoftsmc_daemon.control.metrics import tracking_metrics
from stoftsmc_daemon.simulate import simulate

CASES = ("I", "II", "III")
ALPHA = 2.0 / 3.0
CHATTER_BUDGET = 0.10          # RMS Δτ per tick ≤ 10 % of the joint's torque limit
C1_GRID = (100.0, 150.0, 200.0, 300.0, 400.0)
C2_GRID = (0.5, 1.0, 2.0, 3.0, 5.0)
LSMC_C1_GRID = (100.0, 150.0, 200.0, 250.0, 300.0, 400.0, 500.0)
L1_GRID = (30.0,)
L2_GRID = (440.0, 1500.0)
L3_GRID = (0.3, 0.6, 0.9, 1.0)
L4_GRID = (30.0, 100.0, 200.0, 300.0, 400.0, 500.0, 700.0)
H_MAX = 0.002   # largest h of `stoftsmc order`: Theorem 1's spectral condition must hold there too
LIMIT = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])   # UR5 URDF effort limits (config: torque_limit null)


def gain_set(base, *, L1, L2, L3, L4, C1, C2, lsmc_C1):
    return base.replace(
        name="trial",
        sto=StoGains(L1=L1, L2=L2, L3=L3, L4=L4),
        ftsmc=FtsmcGains(C1=C1, C2=C2, alpha=ALPHA), lsmc=LsmcGains(C1=lsmc_C1))


def run(cfg, gs, law, case, duration):
    c = cfg.with_gain_set(gs)
    res = simulate(c, case, law=law, gains="trial", duration=duration)
    return tracking_metrics(res.e1, res.tau, res.saturated)


def score(cfg, gs, law, duration, cases=CASES):
    total, per_case = 0.0, {}
    for case in cases:
        m = run(cfg, gs, law, case, duration)
        per_case[case] = m
        if max(m["saturated_fraction"]) >= 0.01 or np.any(np.array(m["chatter_nm"]) > CHATTER_BUDGET * LIMIT):
            total = float("inf")
        else:
            total += sum(m["mae_deg"]) + sum(m["maxe_deg"])
    return total, per_case


def show(tag, params, law, j, per_case):
    rel = max(max(np.array(m["chatter_nm"]) / LIMIT) for m in per_case.values())
    sat = max(max(m["saturated_fraction"]) for m in per_case.values())
    raw = sum(sum(m["mae_deg"]) + sum(m["maxe_deg"]) for m in per_case.values())
    print(f"  {tag} {law:9s} {params}  J={j:.5f} (unconstrained {raw:.5f})  max chatter/limit={rel:.3f}  "
          f"max sat={sat:.4f}", flush=True)


def search_c(cfg, base, sto, duration, c1_grid, c2_grid):
    best_f, best_l = (float("inf"), None), (float("inf"), None)
    for c1, c2 in itertools.product(c1_grid, c2_grid):
        gs = gain_set(base, **sto, C1=c1, C2=c2, lsmc_C1=c1)
        j, pc = score(cfg, gs, "sto-ftsmc", duration)
        show("ftsmc", f"C1={c1:g} C2={c2:g}", "sto-ftsmc", j, pc)
        best_f = min(best_f, (j, (c1, c2)), key=lambda t: t[0])
    for c1 in LSMC_C1_GRID:
        gs = gain_set(base, **sto, C1=c1, C2=1.0, lsmc_C1=c1)
        j, pc = score(cfg, gs, "sto-lsmc", duration)
        show("lsmc ", f"C1={c1:g}", "sto-lsmc", j, pc)
        best_l = min(best_l, (j, c1), key=lambda t: t[0])
    return best_f, best_l


def check(cfg, gs):
    """Full-length runs of the three paper laws; print and return the claim table."""
    ok_all = True
    out = {}
    for case in CASES:
        ms = {law: run(cfg, gs, law, case, None) for law in ("sto-ftsmc", "sto-lsmc", "dem-ftsmc")}
        out[case] = ms
        f, l, d = ms["sto-ftsmc"], ms["sto-lsmc"], ms["dem-ftsmc"]
        print(f"Case {case}:")
        for key in ("mae_deg", "maxe_deg", "chatter_nm", "saturated_fraction"):
            for law, m in ms.items():
                print(f"  {key:18s} {law:9s} " + " ".join(f"{x:9.3g}" for x in m[key]))
        for key in ("mae_deg", "maxe_deg"):
            bad = [i + 1 for i in range(6) if not (f[key][i] < l[key][i] and f[key][i] < d[key][i])]
            print(f"  {key}: FTSMC lowest on every joint: {'yes' if not bad else 'NO, joints ' + str(bad)}")
            ok_all &= not bad
        bad = [i + 1 for i in range(6) if not f["chatter_nm"][i] < d["chatter_nm"][i]]
        print(f"  chatter FTSMC < DEM on every joint: {'yes' if not bad else 'NO, joints ' + str(bad)}; "
              f"FTSMC/LSMC ratio " + " ".join(f"{a / b:.2f}" for a, b in zip(f["chatter_nm"], l["chatter_nm"])))
        ok_all &= not bad
        sat = max(f["saturated_fraction"])
        print(f"  FTSMC saturated fraction max {sat:.4f} (< 0.01: {'yes' if sat < 0.01 else 'NO'})")
        ok_all &= sat < 0.01
    print("ALL CLAIMS HOLD" if ok_all else "SOME CLAIMS DO NOT HOLD")
    return ok_all, out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="config/ur5.yaml")
    p.add_argument("--screen", type=float, default=4.0, help="screening run length, s (default 4: covers the Case II/III events)")
    p.add_argument("--check", nargs=7, type=float, metavar=("L1", "L2", "L3", "L4", "C1", "C2", "LC1"),
                   help="skip the search; only run the full-length check of these gains")
    args = p.parse_args(argv)
    cfg = load_config(args.config)
    base = cfg.gains("tuned")
    t0 = time.time()
    if args.check:
        L1, L2, L3, L4, C1, C2, LC1 = args.check
        ok, _ = check(cfg, gain_set(base, L1=L1, L2=L2, L3=L3, L4=L4, C1=C1, C2=C2, lsmc_C1=LC1))
        return 0 if ok else 1
    sto = dict(L1=30.0, L2=440.0, L3=0.3, L4=30.0)
    print(f"stage 1: (C1, C2) grid with STO {sto}, {args.screen:g} s runs", flush=True)
    (jf, (c1, c2)), (jl, lc1) = search_c(cfg, base, sto, args.screen, C1_GRID, C2_GRID)
    print(f"stage 1 best: FTSMC C1={c1:g} C2={c2:g} J={jf:.5f}; LSMC C1={lc1:g} J={jl:.5f}  [{time.time() - t0:.0f} s]")
    print("stage 2: shared STO gains (chosen by FTSMC's score; LSMC scored with the same set)", flush=True)
    best = (float("inf"), sto)
    for L1, L2, L3, L4 in itertools.product(L1_GRID, L2_GRID, L3_GRID, L4_GRID):
        s = dict(L1=L1, L2=L2, L3=L3, L4=L4)
        # Theorem 1 needs the spectral radius of A (eq. 13) below 1; skip sets that violate it
        # at every h of the order-of-accuracy sweep (0.25 .. 2 ms, `stoftsmc order`), since L3, L4 are per tick
        radii = [max(abs(np.linalg.eigvals(np.array([[1.0 - L3, h], [-L4, 1.0]])))) for h in (cfg.h, H_MAX)]
        if max(radii) >= 1.0:
            print(f"  sto   skip L1={L1:g} L3={L3:g} L4={L4:g}: spectral radius of A >= 1 "
                  f"(h = {cfg.h * 1e3:g} ms: {radii[0]:.3f}, h = {H_MAX * 1e3:g} ms: {radii[1]:.3f})")
            continue
        gs = gain_set(base, **s, C1=c1, C2=c2, lsmc_C1=lc1)
        j, pc = score(cfg, gs, "sto-ftsmc", args.screen)
        show("sto  ", f"L1={L1:g} L2={L2:g} L3={L3:g} L4={L4:g}", "sto-ftsmc", j, pc)
        jl2, pcl = score(cfg, gs, "sto-lsmc", args.screen)
        show("sto  ", f"L1={L1:g} L2={L2:g} L3={L3:g} L4={L4:g}", "sto-lsmc", jl2, pcl)
        best = min(best, (j, s), key=lambda t: t[0])
    sto = best[1]
    print(f"stage 2 best STO {sto}  [{time.time() - t0:.0f} s]")
    print("stage 3: (C1, C2) grid again with that STO set", flush=True)
    (jf, (c1, c2)), (jl, lc1) = search_c(cfg, base, sto, args.screen, C1_GRID, C2_GRID)
    print(f"stage 3 best: FTSMC C1={c1:g} C2={c2:g} J={jf:.5f}; LSMC C1={lc1:g} J={jl:.5f}  [{time.time() - t0:.0f} s]")
    print(f"stage 4: full-length check of L1={sto['L1']:g} L2={sto['L2']:g} L3={sto['L3']:g} L4={sto['L4']:g} "
          f"C1={c1:g} C2={c2:g} alpha=2/3 LSMC C1={lc1:g}", flush=True)
    ok, _ = check(cfg, gain_set(base, **sto, C1=c1, C2=c2, lsmc_C1=lc1))
    print(f"done in {time.time() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
