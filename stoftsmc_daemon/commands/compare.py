"""``stoftsmc compare``: the paper's three controllers and the two conventional
baselines on the identical plant, reference and seed (Table 2 and Figures 2–4).
The list is the law table's groups "paper" and "baseline"."""

from __future__ import annotations

from pathlib import Path

from ..control.metrics import markdown_table, tracking_metrics
from ..errors import InputError
from ..plots import write_figures
from .common import add_case, add_config, add_sim_options, compared_laws, read_config, results_json, write_json
from .runlog import add_log_option, simulate_logged


def add_arguments(parser) -> None:
    add_config(parser)
    add_case(parser)
    add_sim_options(parser)
    parser.add_argument("--json", metavar="OUT", help="write the metrics of every controller as JSON")
    parser.add_argument("--plots", metavar="DIR", help="write PNG figures (tracking error, disturbance estimate, inputs)")
    add_log_option(parser, "--out", "DIR", "write one MCAP log per controller into DIR")


def run(args) -> int:
    cfg = read_config(args)
    if args.out:
        try:
            Path(args.out).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--out {args.out}: cannot create folder ({exc.strerror})") from None
    runs, metrics = {}, {}
    for law in compared_laws():
        out = str(Path(args.out) / f"case{args.case}-{law}.mcap") if args.out else None
        if args.plots and out is None:
            from ..simulate import simulate

            res = simulate(cfg, args.case, law=law, gains=args.gains, duration=args.duration, seed=args.seed,
                           integrator=args.integrator, with_disturbance=True)
        else:
            res = simulate_logged(cfg, args, law, out)
        runs[law] = res
        metrics[law] = tracking_metrics(res.e1, res.tau, res.saturated)
    duration = len(next(iter(runs.values())).t) * cfg.h
    print(f"Case {args.case}, gains {args.gains or cfg.controller.gains}, {duration:g} s at h = {cfg.h:g} s, "
          f"plant {args.integrator or cfg.plant.integrator}, seed {cfg.seed if args.seed is None else args.seed}")
    print(markdown_table(metrics))
    write_json(args.json, results_json(args.case, cfg.h, duration, metrics))
    if args.plots:
        for path in write_figures(runs, args.plots, args.case):
            print(f"figure: {path}")
    return 0
