"""``stoftsmc log-export FILE... --full OUT``: rebuild full records from a compact log (or series, or folder).

The derived fields (s, z2, z3, tau_cmd) come from re-running the logged controller on
the logged inputs with the code of ``replay --check`` (:mod:`stoftsmc_daemon.log_rerun`),
so the export is what the run computed, bit for bit. OUT is one full-level MCAP file
with the same config and events.
"""

from __future__ import annotations

import argparse
import os


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="MCAP log files or a folder of one run")
    parser.add_argument("--full", required=True, metavar="OUT", help="write the full-level log here (.mcap)")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")


def run(args: argparse.Namespace) -> int:
    from stoftsmc_base.errors import InputError

    from ..log import CycleLogger, read_log
    from ..log_rerun import complete
    from ..replay_check import logged_controller

    if not args.full.endswith(".mcap"):
        raise InputError(f"--full {args.full}: expected a .mcap file name")
    if os.path.exists(args.full) and not args.force:
        raise InputError(f"--full {args.full}: already exists (use --force to overwrite)")
    log = read_log(args.files)
    level = log.level
    complete(log, logged_controller(log.config))
    c = log.cycles
    ev = sorted(log.events, key=lambda e: e["tick"])
    with CycleLogger(args.full, log.config, level="full", drop_when_full=False, resume=log.meta.get("resume")) as out:
        rec = out.record
        e = 0
        for k in range(log.n):
            while e < len(ev) and ev[e]["tick"] <= c["tick"][k]:
                out.record["tick"][0] = c["tick"][k]
                out.event(ev[e]["level"], ev[e]["kind"], ev[e]["reason"], tick=ev[e]["tick"], t=ev[e]["t"],
                          data=ev[e].get("data"))
                e += 1
            for name in rec.dtype.names:
                rec[name][0] = c[name][k]
            out.commit()
        for rest in ev[e:]:
            out.event(rest["level"], rest["kind"], rest["reason"], tick=rest["tick"], t=rest["t"], data=rest.get("data"))
    print(f"exported {log.n} ticks from {len(log.files)} {level} file(s) -> {args.full} (full records)")
    return 0
