"""``stoftsmc log-recover IN OUT``: rewrite a truncated MCAP log (writer killed) as a complete, indexed file."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="truncated or damaged .mcap file")
    parser.add_argument("output", metavar="OUT", help="where to write the recovered .mcap file")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")


def run(args: argparse.Namespace) -> int:
    from ..log.recover import recover  # imported here so `stoftsmc --help` does not load mcap

    rep = recover(args.input, args.output, force=args.force)
    topics = ", ".join(f"{t}: {n}" for t, n in sorted(rep.per_topic.items()))
    state = "input was complete" if rep.complete_input else f"input damaged: {rep.stop}; {rep.lost_bytes} bytes after it unreadable"
    print(f"recovered {rep.messages} messages ({topics}) from {args.input} -> {args.output}; {state}")
    return 0
