"""``stoftsmc tune``: multi-objective gain tuning of one law (or every compared law) on Optuna.

The study (objectives, constraints, the laws' declared search space, storage, worker processes,
the Pareto figure) is :mod:`stoftsmc_daemon.tuning`. This verb checks the options, runs it per law
with the same budget each (``--trials`` trials of the same cases, duration and seed), prints the
chosen trial (lowest MAE on the Pareto front with chatter at most ``--max-chatter``, else the
lowest chatter) as a new gain set, and with ``--write`` puts it into the YAML (comments kept, the
block appended under ``gains:``). ``--storage URL`` (e.g. ``postgresql://host/db``) lets processes
on several machines join one study (run the same command on each).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stoftsmc_base.errors import InputError

from ..config import CASES, load_config
from ..tuning import chosen_gain_set, tune_law

OPTUNA_MISSING = "tune: needs optuna (pip install 'stoftsmc[tune]')"


def add_arguments(parser) -> None:
    from ..control.laws import LAWS

    parser.add_argument("--config", metavar="F", required=True, help="YAML configuration (file or shipped name)")
    parser.add_argument("--law", metavar="LAW", required=True, choices=(*LAWS, "all"),
                        help=f"law to tune: {', '.join(LAWS)}, or all (the compared laws, same budget each)")
    parser.add_argument("--trials", type=int, required=True, metavar="N", help="trials per law (the budget)")
    parser.add_argument("--storage", metavar="URL", help="Optuna storage URL (sqlite:///f.db, postgresql://...)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes on this machine")
    parser.add_argument("--study", metavar="NAME", help="study name (default: tune-<law>)")
    parser.add_argument("--gains", metavar="NAME", help="gain set to start from (default: controller.gains)")
    parser.add_argument("--name", metavar="SET", help="name of the gain set written (default: tuned-<law>)")
    parser.add_argument("--cases", default=",".join(CASES), metavar="I,II,III", help="cases per trial")
    parser.add_argument("--duration", type=float, metavar="S", help="simulated seconds per case (default: the case's)")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="sampler seed (default %(default)s)")
    parser.add_argument("--max-chatter", type=float, default=15.0, metavar="NM",
                        help="chatter (joints 1-3) the written set must stay below, if any trial does (default %(default)g)")
    parser.add_argument("--out", metavar="DIR", default="tune-out", help="folder of the Pareto PNG and SQLite file")
    parser.add_argument("--write", action="store_true", help="write the chosen gain set into the config file")


# ----------------------------------------------------------------------------- YAML


def gain_set_yaml(name: str, gs, comment: str) -> str:
    lines = [f"  {name}:{' ' * max(1, 25 - len(name))}# {comment}"]
    for key, sec in gs.sections.items():
        items = []
        for k, v in sec.model_dump().items():
            arr = np.atleast_1d(np.asarray(v, dtype=float))
            val = f"{float(arr[0]):.6g}" if np.all(arr == arr[0]) else "[" + ", ".join(f"{x:.6g}" for x in arr) + "]"
            items.append(f"{k}: {val}")
        lines.append(f"    {key}: {{{', '.join(items)}}}")
    return "\n".join(lines) + "\n"


def write_gain_set(path: Path, name: str, block: str) -> None:
    """Put ``block`` under the top-level ``gains:`` (replacing a set of that name), keeping every comment."""
    text = path.read_text().splitlines(keepends=True)
    try:
        g = next(i for i, line in enumerate(text) if line.rstrip().startswith("gains:") and not line.startswith(" "))
    except StopIteration:
        raise InputError(f"{path}: no top-level gains: section to write into") from None
    end = next((i for i in range(g + 1, len(text)) if text[i].strip() and not text[i].startswith((" ", "#"))),
               len(text))
    start = next((i for i in range(g + 1, end) if text[i].startswith(f"  {name}:")), None)
    if start is not None:
        stop = next((i for i in range(start + 1, end) if text[i].startswith("  ") and not text[i].startswith("   ")
                     and text[i].strip() and not text[i].lstrip().startswith("#")), end)
        text[start:stop] = [block]
    else:
        while end > g + 1 and not text[end - 1].strip():
            end -= 1
        text[end:end] = [block]
    path.write_text("".join(text))


def run(args) -> int:
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise InputError(OPTUNA_MISSING) from None
    if args.trials < 1 or args.jobs < 1:
        raise InputError(f"--trials/--jobs: expected positive numbers, got {args.trials}/{args.jobs}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration: expected a positive number of seconds, got {args.duration!r}")
    cfg = load_config(args.config)
    cfg.gains(args.gains)
    from ..control.laws import compared_laws

    laws = compared_laws() if args.law == "all" else (args.law,)
    for law in laws:
        r = tune_law(args.config, law, cfg, trials=args.trials, jobs=args.jobs, storage=args.storage,
                     study_name=args.study, gains=args.gains, cases=args.cases, duration=args.duration,
                     seed=args.seed, out=args.out, max_chatter=args.max_chatter)
        print(f"{law}: {r['trials']} trials ({r['feasible']} feasible) in {r['wall_s']:.1f} s wall, "
              f"storage {r['storage']}, study {r['study']}; Pareto front {len(r['front'])} trial(s); "
              f"figure {r['figure']}")
        if r["chosen"] is None:
            print(f"  {law}: no feasible trial; nothing written")
            continue
        t = r["chosen"]
        print(f"  chosen trial {t.number}: MAE {t.values[0]:.4g} deg, chatter {t.values[1]:.4g} N·m, "
              f"saturated {t.user_attrs['saturated']:.4f}, delay radius {t.user_attrs['delay_radius']:.4f}")
        gs = chosen_gain_set(t, law, cfg.gains(args.gains), cfg.h)
        name = args.name or f"tuned-{law}"
        block = gain_set_yaml(name, gs, f"stoftsmc tune --law {law} --trials {args.trials}: trial {t.number}, "
                                        f"MAE {t.values[0]:.3g} deg, chatter {t.values[1]:.3g} N·m")
        print(block, end="")
        if args.write:
            if not Path(args.config).is_file():
                raise InputError(f"--write: {args.config} is not a file (give the YAML's path)")
            write_gain_set(Path(args.config), name, block)
            load_config(args.config)          # the file must still load
            print(f"  wrote gain set {name!r} into {args.config}")
    return 0
