"""Arguments and output helpers shared by the CLI verbs (argparse options, the JSON results file)."""

from __future__ import annotations

import json
from pathlib import Path

from stoftsmc_base.errors import InputError

from ..config import CASES, Config, load_config
from ..control.laws import LAWS


def add_law_choice(parser, flag: str = "--controller") -> None:
    """``--controller`` with the law table's names as choices (read when the parser is built)."""
    parser.add_argument(flag, choices=tuple(LAWS), default=None, metavar="LAW",
                        help=f"control law: {', '.join(LAWS)} (default: the config's controller.law)")


def add_log_option(parser, flag: str, metavar: str, help_text: str) -> None:
    parser.add_argument(flag, metavar=metavar, help=help_text)


def add_config(parser, required: bool = True) -> None:
    parser.add_argument("--config", metavar="F", required=required,
                        help="YAML configuration: a file, or a shipped config's name (ur5, demo)")


def add_case(parser, default: str | None = "I") -> None:
    parser.add_argument("--case", choices=CASES, default=default,
                        help="paper case: I tracking, II unknown payload, III abrupt external force (default %(default)s)")


def add_sim_options(parser) -> None:
    parser.add_argument("--duration", type=positive_float, metavar="S", help="simulated seconds (default: the case's)")
    parser.add_argument("--gains", metavar="NAME", help="gain set from the config (default: controller.gains)")
    parser.add_argument("--seed", type=int, metavar="N", help="noise seed (default: the config's seed)")
    parser.add_argument("--integrator", choices=("continuous", "discrete"),
                        help="plant integrator (default: plant.integrator)")


def positive_float(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def read_config(args) -> Config:
    cfg = load_config(args.config)
    if getattr(args, "gains", None):
        cfg.gains(args.gains)  # fail early, naming the set
    return cfg


def write_json(path: str | None, data: dict) -> None:
    if not path:
        return
    try:
        Path(path).write_text(json.dumps(data, indent=2) + "\n")
    except OSError as exc:
        raise InputError(f"--json {path}: cannot write ({exc.strerror})") from None


def results_json(case: str, h: float, duration: float, controllers: dict) -> dict:
    """The stable JSON shape of sim, compare and replay."""
    return {"case": case, "h": h, "duration": duration, "controllers": controllers}
