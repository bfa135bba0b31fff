"""The ``stoftsmc`` command line: a table of verbs, each in its own module of this package (verbs only:
the library code they share lives in the package above).

Each verb module provides ``add_arguments(parser)`` and ``run(args) -> int``.
This file only dispatches, sends the project's module loggers (``logging.getLogger(__name__)``
in ``stoftsmc_daemon.*`` and ``stoftsmc_drivers.*``, INFO and up) to stderr as bare
messages, and turns project errors into one line on stderr: exit 0 success, 2 bad
input (:class:`~.errors.InputError`), 1 runtime failure. A verb's results (reports,
file paths, the simulated drive's ready line) stay on stdout.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from stoftsmc_base.errors import StoftsmcError

from .. import __version__

# verb -> (module, one-line help). Modules are imported only when their verb runs,
# so `stoftsmc --help` stays fast and a missing optional piece breaks one verb only.
VERBS: dict[str, tuple[str, str]] = {
    "sim": ("stoftsmc_daemon.cli.sim", "simulate one controller on the offline plant"),
    "compare": ("stoftsmc_daemon.cli.compare", "run every registered law (the paper's, baselines, ...) on one case"),
    "tune": ("stoftsmc_daemon.cli.tune", "tune one law's gains on Optuna (tracking error vs chatter)"),
    "order": ("stoftsmc_daemon.cli.order", "order-of-accuracy sweep of the ultimate error bound over h"),
    "check-config": ("stoftsmc_daemon.cli.check_config", "validate a config; print gain theory and bus budget"),
    "replay": ("stoftsmc_daemon.cli.replay", "metrics and figures from a log; --check re-runs the controller"),
    "log-recover": ("stoftsmc_daemon.cli.log_recover", "rewrite a truncated MCAP log as a complete, indexed file"),
    "log-export": ("stoftsmc_daemon.cli.log_export", "rebuild full records from a compact log (--full OUT)"),
    "simdrive": ("stoftsmc_daemon.cli.simdrive", "act as the configured CiA 402 drives with the simulated arm behind them"),
    "run": ("stoftsmc_daemon.cli.run", "the daemon: control the arm over CAN at 1/h"),
    "ctl": ("stoftsmc_daemon.cli.ctl", "talk to a running daemon's command port (state, watch, move, ...)"),
    "install-systemd": ("stoftsmc_daemon.cli.install_systemd", "install the systemd unit, config and CAN links' networkd files"),
    "demo": ("stoftsmc_daemon.cli.demo", "simulated drives + daemon on the built-in bus, then metrics"),
}


DESCRIPTION = ("stoftsmc: a CAN-bus drive controller for 6-DoF arms (STO-FTSMC), its simulated drives, "
               "offline simulator and log tools")
LOGGERS = ("stoftsmc_daemon", "stoftsmc_drivers")


class _StderrHandler(logging.StreamHandler):
    """The message alone, to whatever ``sys.stderr`` is at the time (tests swap it)."""

    def __init__(self):
        super().__init__(sys.stderr)
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


def setup_logging(level: int = logging.INFO) -> None:
    """One stderr handler on the project's loggers (idempotent: main() may run many times in a process)."""
    for name in LOGGERS:
        lg = logging.getLogger(name)
        for h in [h for h in lg.handlers if isinstance(h, _StderrHandler)]:
            lg.removeHandler(h)
        lg.addHandler(_StderrHandler())
        lg.setLevel(level)
        lg.propagate = False


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and one line for usage errors (argparse's default is 2 too)."""

    def error(self, message: str) -> None:
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="stoftsmc", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"stoftsmc {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    for name, (module, help_text) in VERBS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == verb:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    verb = next((a for a in argv if not a.startswith("-")), None)
    if verb not in VERBS:
        verb = None
    parser = build_parser(verb)
    args = parser.parse_args(argv)
    if args.verb is None:
        parser.print_help()
        return 2
    setup_logging()
    try:
        return int(importlib.import_module(VERBS[args.verb][0]).run(args) or 0)
    except StoftsmcError as exc:
        for line in str(exc).splitlines() or [""]:   # a config error: one line per problem
            print(f"stoftsmc {args.verb}: {line}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"stoftsmc {args.verb}: interrupted", file=sys.stderr)
        return 130
