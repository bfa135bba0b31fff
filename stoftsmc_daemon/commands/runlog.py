"""The CLI's side of logging a simulated run: the ``--out`` option and ``simulate`` with a cycle log.

The record and the run-config message live in :mod:`stoftsmc_daemon.log.record` and
:mod:`stoftsmc_daemon.log.runconfig` (the daemon writes them too)."""

from __future__ import annotations

from ..config import Config
from ..log.record import fill_record
from ..log.runconfig import run_config_message


def add_log_option(parser, flag: str, metavar: str, help_text: str) -> None:
    parser.add_argument(flag, metavar=metavar, help=help_text)


def simulate_logged(cfg: Config, args, law: str | None, out_path: str | None):
    """``simulate`` with the CLI's options; writes the MCAP log when ``out_path`` is set."""
    from ..simulate import simulate

    kwargs = dict(law=law, gains=args.gains, duration=args.duration, seed=args.seed, integrator=args.integrator)
    if not out_path:
        return simulate(cfg, args.case, **kwargs)
    from ..log import CycleLogger

    law_name = law or cfg.controller.law
    gains = args.gains or cfg.controller.gains
    seed = cfg.seed if args.seed is None else args.seed
    meta = run_config_message(cfg, law_name, gains, args.case, seed, args.integrator, "sim")
    # Offline nothing is real-time: wait for the writer rather than drop ticks.
    logger = CycleLogger(out_path, meta, drop_when_full=False, **cfg.log.logger_options())
    logger.start()
    rec = logger.record[0]
    h = cfg.h
    from ..log.resume import StateCopier
    copiers = {}  # the controller's state goes with each record (log: replay may start at any file)

    def sink(k, q, refs, ctrl, d_true, q_true=None):
        fill_record(rec, k, h, q, refs, ctrl.out, d_true=d_true, q_true=q_true)
        (copiers.get(id(ctrl)) or copiers.setdefault(id(ctrl), StateCopier(logger, ctrl)))()
        logger.commit()

    try:
        return simulate(cfg, args.case, sink=sink, with_disturbance=True, **kwargs)
    except Exception as exc:
        logger.event("error", "fault", str(exc))
        raise
    finally:
        logger.close()
