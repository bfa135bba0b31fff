"""``stoftsmc compare``: the paper's three controllers, the two delay-compensated ones and the
two conventional baselines on the identical plant, reference and seed (Table 2 and Figures
2–4), then every other registered law. The list is the law table's groups "paper", "compensated"
and "baseline", then the rest (``compared_laws(every=True)``). Each law runs with the drive
feedback it declares (``Law.feedback``): the config's ``bus.cia402.feedback`` where the law works
with it, else the law's first (sto-ftsmc-ej-motor on a dual-encoder config: motor only).

``--seeds N`` runs every law on seeds ``seed .. seed+N−1`` (the plant's measurement noise)
and prints Table 2 per joint as mean ± 95 % CI with paired comparisons (:mod:`..control.seed_stats`);
``--case all`` runs Cases I–III.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stoftsmc_base.errors import InputError, RuntimeFault

from ..config import CASES
from ..control import seed_stats as seedstats
from ..control.laws import LAWS, compared_laws
from ..control.metrics import markdown_table, run_metrics
from ..logged_sim import simulate_logged
from ..plant.core import feedback_of
from ..plots import write_figures
from .common import add_config, add_log_option, add_sim_options, read_config, results_json, write_json


def add_arguments(parser) -> None:
    add_config(parser)
    parser.add_argument("--case", choices=(*CASES, "all"), default="I",
                        help="paper case: I tracking, II unknown payload, III abrupt external force, "
                             "all = I-III (default %(default)s)")
    add_sim_options(parser)
    parser.add_argument("--seeds", type=int, metavar="N", default=None,
                        help="run seeds seed..seed+N-1 per law and case; report mean ± 95 %% CI and "
                             "paired comparisons (default: one run at --seed)")
    parser.add_argument("--per-law-gains", metavar="PREFIX",
                        help="law L runs gain set PREFIX<L> where the config has it (e.g. tuned- for the sets "
                             "`stoftsmc tune --law all` writes), else --gains")
    parser.add_argument("--json", metavar="OUT", help="write the metrics of every controller as JSON")
    parser.add_argument("--plots", metavar="DIR",
                        help="write PNG figures (tracking error, disturbance estimate, inputs; first seed)")
    add_log_option(parser, "--out", "DIR", "write one MCAP log per controller into DIR (single seed only)")


def gains_of(cfg, args, law) -> str | None:
    """The gain set ``law`` runs: ``PREFIX<law>`` with --per-law-gains where it exists, else --gains."""
    prefix = getattr(args, "per_law_gains", None)
    if prefix and f"{prefix}{law}" in cfg.gain_sets:
        return f"{prefix}{law}"
    return args.gains


def feedback_for(cfg, law: str) -> str:
    """The drive feedback ``law`` runs with: the config's where the law works with it, else the law's first."""
    own, needs = feedback_of(cfg), LAWS[law].feedback
    return own if own in needs else needs[0]


def _run(cfg, args, case, law, seed, out=None, want_plots=False):
    from ..simulate import simulate

    gains, feedback = gains_of(cfg, args, law), feedback_for(cfg, law)
    if out is None and (want_plots or args.seeds):
        return simulate(cfg, case, law=law, gains=gains, duration=args.duration, seed=seed,
                        integrator=args.integrator, with_disturbance=want_plots, feedback=feedback)
    return simulate_logged(cfg, case, law, out, gains=gains, duration=args.duration, seed=seed,
                           integrator=args.integrator, feedback=feedback)


def _nan_metrics(n: int) -> dict:
    return {k: [float("nan")] * n for k in seedstats.METRICS}


def run(args) -> int:
    cfg = read_config(args)
    if args.seeds is not None and args.seeds < 1:
        raise InputError(f"--seeds: expected a positive number of seeds, got {args.seeds}")
    if args.out and args.seeds:
        raise InputError("--out: one log per controller needs a single seed (drop --seeds)")
    if args.out:
        try:
            Path(args.out).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out {args.out}: cannot create folder ({exc.strerror})") from None
    cases = list(CASES) if args.case == "all" else [args.case]
    seed0 = cfg.seed if args.seed is None else args.seed
    seeds = list(range(seed0, seed0 + (args.seeds or 1)))
    laws = compared_laws(every=True)
    doc: dict = {"h": cfg.h, "gains": args.gains or cfg.controller.gains, "seeds": seeds, "cases": {},
                 "gains_per_law": {law: gains_of(cfg, args, law) or cfg.controller.gains for law in laws},
                 "feedback_per_law": {law: feedback_for(cfg, law) for law in laws}}
    other = {law: fb for law, fb in doc["feedback_per_law"].items() if fb != feedback_of(cfg)}
    if other:
        print(f"drive feedback {feedback_of(cfg)}; " + ", ".join(f"{k} on {v}" for k, v in other.items()))
    if args.per_law_gains:
        print("gain sets: " + ", ".join(f"{k} {v}" for k, v in doc["gains_per_law"].items()))
    for case in cases:
        runs, samples, failed = {}, {}, []
        for law in laws:
            per = {k: [] for k in seedstats.METRICS}
            for j, seed in enumerate(seeds):
                out = str(Path(args.out) / f"case{case}-{law}.mcap") if args.out else None
                try:
                    res = _run(cfg, args, case, law, seed, out, want_plots=bool(args.plots) and j == 0)
                    m = run_metrics(res.q_ref, res.q_true, res.e1, res.tau, res.saturated)
                except RuntimeFault as exc:   # an unstable law on this plant: reported, not fatal
                    failed.append(f"{law} seed {seed}: {exc}")
                    res, m = None, _nan_metrics(6)
                if j == 0 and res is not None:
                    runs[law] = res
                for k in seedstats.METRICS:
                    per[k].append(m[k])
            samples[law] = per
        duration = args.duration or cfg.cases[case].duration
        print(f"Case {case}, gains {doc['gains']}, {duration:g} s at h = {cfg.h:g} s, plant {cfg.plant.profile} "
              f"({args.integrator or cfg.plant.integrator}), controller delay {cfg.controller.actuation_delay_ticks}, "
              f"plant delay {cfg.plant.delay_ticks}, seeds {seeds[0]}..{seeds[-1]}")
        for f in failed:
            print(f"  diverged: {f}")
        if args.seeds:
            summary = seedstats.summarize(samples)
            pairs = seedstats.comparisons(samples)
            print(seedstats.markdown(summary, pairs, case, seeds))
            doc["cases"][case] = {"duration": duration, "summary": summary, "paired_mae": pairs,
                                  "samples": samples, "diverged": failed}
        else:
            metrics = {law: {k: v[0] for k, v in per.items()} for law, per in samples.items()}
            metrics.update({law: run_metrics(r.q_ref, r.q_true, r.e1, r.tau, r.saturated) for law, r in runs.items()})
            print(markdown_table(metrics))
            doc["cases"][case] = results_json(case, cfg.h, duration, metrics)
        if args.plots and runs:
            for path in write_figures(runs, args.plots, case):
                print(f"figure: {path}")
    if not args.seeds and len(cases) == 1:
        doc = doc["cases"][cases[0]]          # the single-run JSON shape of sim and replay
    write_json(args.json, _finite(doc))
    return 0


def _finite(x):
    """NaN (a diverged run) → null, so the JSON is strict."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    return x
