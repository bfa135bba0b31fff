"""``stoftsmc log-recover IN... OUT``: rewrite truncated MCAP logs (writer killed) as complete, indexed files.

One file IN: OUT is the recovered file. Several files or a folder (a rotated series):
OUT is a folder, created if missing, that receives every file under its own name,
so the series reads back as one run (``replay OUT``).
"""

from __future__ import annotations

import argparse
import os


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("inputs", nargs="+", metavar="IN", help="truncated or damaged .mcap file(s), or a folder")
    parser.add_argument("output", metavar="OUT", help="the recovered .mcap file, or a folder for a series")
    parser.add_argument("--force", action="store_true", help="overwrite OUT (or files in it) if it exists")


def run(args: argparse.Namespace) -> int:
    from stoftsmc_base.errors import InputError

    from ..log.reader import expand_paths
    from ..log.recover import recover  # imported here so `stoftsmc --help` does not load mcap

    series = len(args.inputs) > 1 or os.path.isdir(args.inputs[0])
    if not series:
        _one(recover, args.inputs[0], args.output, args.force)
        return 0
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise InputError(f"{args.output}: several inputs need OUT to be a folder")
    os.makedirs(args.output, exist_ok=True)
    for src in expand_paths(args.inputs):
        _one(recover, src, os.path.join(args.output, os.path.basename(src)), args.force)
    return 0


def _one(recover, src: str, dst: str, force: bool) -> None:
    rep = recover(src, dst, force=force)
    topics = ", ".join(f"{t}: {n}" for t, n in sorted(rep.per_topic.items()))
    state = "input was complete" if rep.complete_input else f"input damaged: {rep.stop}; {rep.lost_bytes} bytes after it unreadable"
    print(f"recovered {rep.messages} messages ({topics}) from {src} -> {dst}; {state}")
