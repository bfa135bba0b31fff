"""Glue between a closed-loop run and the cycle log: what goes in ``/stoftsmc/config``
and how one tick becomes one ``/stoftsmc/cycle`` record. The daemon and the
offline simulator both use it, so their logs replay the same way."""

from __future__ import annotations

import numpy as np

from .. import __version__
from ..config import Config
from ..model import file_sha256, resolve_urdf


def add_log_option(parser, flag: str, metavar: str, help_text: str) -> None:
    parser.add_argument(flag, metavar=metavar, help=help_text)


def run_config_message(cfg: Config, law: str, gains: str, case: str | None, seed: int,
                       integrator: str | None, source: str) -> dict:
    """The fully resolved run description stored once per log (and per rotated file)."""
    urdf = resolve_urdf(cfg.robot.urdf)
    g = cfg.gains(gains)
    return {
        "software_version": __version__,
        "source": source,
        "config_file": cfg.source,
        "config": cfg.raw,
        "law": law,
        "gains": gains,
        "gain_values": {
            "L1": g.sto.L1.tolist(), "L2": g.sto.L2.tolist(), "L3": g.sto.L3.tolist(), "L4": g.sto.L4.tolist(),
            "ftsmc_C1": g.ftsmc_C1.tolist(), "ftsmc_C2": g.ftsmc_C2.tolist(), "alpha": g.alpha,
            "lsmc_C1": g.lsmc_C1.tolist(), "pd_Kp": g.pd_Kp.tolist(), "pd_Kd": g.pd_Kd.tolist(),
            "ctc_Kp": g.ctc_Kp.tolist(), "ctc_Kd": g.ctc_Kd.tolist(),
        },
        "h": cfg.h,
        "case": case,
        "seed": seed,
        "integrator": integrator or cfg.plant.integrator,
        "velocity_source": cfg.controller.velocity_source,
        "relaxation": cfg.controller.relaxation,
        "urdf_path": str(urdf),
        "urdf_sha256": file_sha256(urdf),
        "plant_errors": {"mass_scale": cfg.plant.mass_scale.tolist(),
                         "inertia_scale": cfg.plant.inertia_scale.tolist()},
        "initial_observer": {"z2": [0.0] * 6, "z3": [0.0] * 6},
    }


def fill_record(rec, k: int, h: float, q, refs, out, current=None, d_true=None, flags_extra: int = 0) -> None:
    """Copy one tick into the logger's preallocated record (fields per stoftsmc_daemon.log.schema)."""
    rec["tick"] = k
    rec["t"] = k * h
    rec["q"] = q
    rec["v"] = out.v
    rec["q_ref"], rec["v_ref"], rec["a_ref"] = refs
    rec["e1"] = out.e1
    rec["e2"] = out.e2
    rec["s"] = out.s
    rec["z2"] = out.z2
    rec["z3"] = out.z3
    rec["tau_cmd"] = out.tau_cmd
    rec["tau"] = out.tau
    rec["current"] = np.nan if current is None else current
    rec["flags"] = out.saturated | flags_extra
    rec["d_true"] = np.nan if d_true is None else d_true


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

    def sink(k, q, refs, ctrl, d_true):
        fill_record(rec, k, h, q, refs, ctrl.out, d_true=d_true)
        (copiers.get(id(ctrl)) or copiers.setdefault(id(ctrl), StateCopier(logger, ctrl)))()
        logger.commit()

    try:
        return simulate(cfg, args.case, sink=sink, with_disturbance=True, **kwargs)
    except Exception as exc:
        logger.event("error", "fault", str(exc))
        raise
    finally:
        logger.close()
