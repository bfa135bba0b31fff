"""What goes in ``/stoftsmc/config``: the fully resolved run description, once per log file.

The daemon and the offline simulator both write it, so their logs replay the same way.
"""

from __future__ import annotations

from .. import __version__
from ..config import Config
from ..model import file_sha256, resolve_urdf


def run_config_message(cfg: Config, law: str, gains: str, case: str | None, seed: int,
                       integrator: str | None, source: str) -> dict:
    """The fully resolved run description stored once per log (and per rotated file)."""
    from ..control.laws import law_class

    law_class(law)  # a law outside the table cannot be replayed: refuse to log it
    urdf = resolve_urdf(cfg.robot.urdf)
    g = cfg.gains(gains)
    return {
        "software_version": __version__,
        "source": source,
        "config_file": cfg.source,
        "config": cfg.raw,
        "law": law,
        "gains": gains,
        "gain_values": g.values(),   # {key: {gain: value}} of the set, e.g. {"sto": {"L1": [...]}, ...}
        "h": cfg.h,
        "case": case,
        "seed": seed,
        "integrator": integrator or cfg.plant.integrator,
        "velocity_source": cfg.controller.velocity_source,
        "relaxation": cfg.controller.relaxation,
        "actuation_delay_ticks": int(cfg.controller.actuation_delay_ticks),
        "urdf_path": str(urdf),
        "urdf_sha256": file_sha256(urdf),
        "plant_errors": {"mass_scale": cfg.plant.mass_scale.tolist(),
                         "inertia_scale": cfg.plant.inertia_scale.tolist()},
        "initial_observer": {"z2": [0.0] * 6, "z3": [0.0] * 6},
    }
