"""``stoftsmc sim``: one controller on the offline plant; Table 2 metrics, JSON, MCAP log."""

from __future__ import annotations

import sys

from ..control.metrics import markdown_table, run_metrics
from ..logged_sim import simulate_logged
from .common import (
    add_case,
    add_config,
    add_law_choice,
    add_log_option,
    add_sim_options,
    read_config,
    results_json,
    write_json,
)


def add_arguments(parser) -> None:
    add_config(parser)
    add_case(parser)
    add_law_choice(parser)
    add_sim_options(parser)
    parser.add_argument("--json", metavar="OUT", help="write the metrics as JSON")
    add_log_option(parser, "--out", "FILE.mcap", "write every tick to this MCAP log")


def run(args) -> int:
    cfg = read_config(args)
    res = simulate_logged(cfg, args.case, args.controller, args.out, gains=args.gains, duration=args.duration,
                          seed=args.seed, integrator=args.integrator)
    metrics = run_metrics(res.q_ref, res.q_true, res.e1, res.tau, res.saturated)
    print(f"Case {args.case}, {res.law}, gains {args.gains or cfg.controller.gains}, "
          f"{len(res.t) * cfg.h:g} s at h = {cfg.h:g} s")
    print(markdown_table({res.law: metrics}))
    write_json(args.json, results_json(args.case, cfg.h, len(res.t) * cfg.h, {res.law: metrics}))
    if args.out:
        print(f"log: {args.out}", file=sys.stdout)
    return 0
