"""``stoftsmc replay FILE...``: Table 2 metrics and figures from a log; ``--check``
re-runs the logged controller on the logged inputs and verifies it bit for bit
(:mod:`stoftsmc_daemon.replay_check`).
"""

from __future__ import annotations

import sys

from stoftsmc_base.errors import LogFormatError

from ..control.metrics import markdown_table, run_metrics
from ..log import read_log
from ..log.schema import SATURATION_MASK
from ..replay_check import check, logged_controller, logged_trace
from .common import results_json, write_json


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="an MCAP log, or every file of a rotated series")
    parser.add_argument("--check", action="store_true",
                        help="re-run the logged controller on the logged inputs; exit 1 at the first tick and field that differ")
    parser.add_argument("--json", metavar="OUT", help="write the metrics as JSON (same shape as compare)")
    parser.add_argument("--plots", metavar="DIR", help="write the figures of compare --plots for this run")


def run(args) -> int:
    log = read_log(args.files)
    meta = log.config
    for key in ("law", "gains", "h", "config"):
        if key not in meta:
            raise LogFormatError(f"{log.files[0]}: /stoftsmc/config has no {key!r}; not a stoftsmc run log")
    c = log.cycles
    n_ticks = len(c["tick"])
    if n_ticks == 0:
        raise LogFormatError(f"{log.files[0]}: the log holds no /stoftsmc/cycle messages")
    law, h = meta["law"], meta["h"]
    if args.plots and not log.derived:  # a compact log: the figures want z3, rebuilt by re-running the law
        from ..log_rerun import complete

        complete(log, logged_controller(meta))
    metrics = run_metrics(c["q_ref"], c["q_true"], c["e1"], c["tau"], c["flags"] & SATURATION_MASK)
    print(f"{len(log.files)} file(s), {n_ticks} ticks ({n_ticks * h:g} s at h = {h:g} s), {law}, "
          f"gains {meta['gains']}, case {meta.get('case')}, source {meta.get('source', '?')}")
    print(markdown_table({law: metrics}))
    write_json(args.json, results_json(meta.get("case"), h, n_ticks * h, {law: metrics}))
    if args.plots:
        from ..plots import write_figures

        for path in write_figures({law: logged_trace(log, meta)}, args.plots, meta.get("case") or "run"):
            print(f"figure: {path}")
    if not args.check:
        return 0
    progress = _Progress(n_ticks)
    verdict = check(log, meta, progress.update)
    progress.done()
    for w in verdict.warnings:
        print(f"replay --check: warning: {w}", file=sys.stderr)
    print(f"replay --check: {verdict.line}", file=sys.stdout if verdict.ok else sys.stderr)
    return 0 if verdict.ok else 1


class _Progress:
    """A one-line progress bar on a terminal for long logs; silent otherwise."""

    def __init__(self, total: int):
        self.total = total
        self.on = total > 20000 and sys.stderr.isatty()
        self.step = max(1, total // 50)

    def update(self, k: int) -> None:
        if self.on and k % self.step == 0:
            done = k * 50 // self.total
            sys.stderr.write(f"\rreplay [{'#' * done}{'.' * (50 - done)}] {k}/{self.total}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.on:
            sys.stderr.write("\r" + " " * 80 + "\r")
