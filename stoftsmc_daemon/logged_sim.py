"""A simulated run with a cycle log: :func:`~.simulate.simulate`, each tick's record into an MCAP file.

The record and the run-config message live in :mod:`stoftsmc_daemon.log.record` and
:mod:`stoftsmc_daemon.run_description` (the daemon writes them too). ``sim --out`` and
``compare --out`` call this.
"""

from __future__ import annotations

from .config import Config
from .controller_state import StateCopier, row_names
from .log import CycleLogger
from .log.record import fill_record
from .run_description import run_config_message
from .simulate import simulate


def simulate_logged(cfg: Config, case: str, law: str | None, out_path: str | None, *, gains: str | None = None,
                    duration: float | None = None, seed: int | None = None, integrator: str | None = None,
                    feedback: str | None = None):
    """``simulate`` of ``case``; every tick's record and the controller state into ``out_path`` when set."""
    kwargs = dict(law=law, gains=gains, duration=duration, seed=seed, integrator=integrator, feedback=feedback)
    if not out_path:
        return simulate(cfg, case, **kwargs)
    law_name = law or cfg.controller.law
    meta = run_config_message(cfg, law_name, gains or cfg.controller.gains, case,
                              cfg.seed if seed is None else seed, integrator, "sim", feedback)
    # Offline nothing is real-time: wait for the writer rather than drop ticks.
    logger = CycleLogger(out_path, meta, drop_when_full=False, state_rows=row_names(meta["state_block"]),
                         **cfg.log.logger_options())
    logger.start()
    rec = logger.record[0]
    h = cfg.h
    copiers = {}  # the controller's state goes with each record (log: replay may start at any file)

    def sink(k, q, refs, ctrl, d_true, q_true=None, q_motor=None):
        fill_record(rec, k, h, q, refs, ctrl.out, d_true=d_true, q_true=q_true, q_motor=q_motor)
        (copiers.get(id(ctrl)) or copiers.setdefault(id(ctrl), StateCopier(logger, ctrl)))()
        logger.commit()

    try:
        return simulate(cfg, case, sink=sink, with_disturbance=True, **kwargs)
    except Exception as exc:
        logger.event("error", "fault", str(exc))
        raise
    finally:
        logger.close()
