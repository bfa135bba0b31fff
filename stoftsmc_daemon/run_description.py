"""What goes in ``/stoftsmc/config``: the fully resolved run description, once per log file.

Built here, by the application, from the config, the law table and the model; the log package
stores it as an opaque JSON document.

The daemon and the offline simulator both write it, so their logs replay the same way.
"""

from __future__ import annotations

import platform
from functools import lru_cache

from . import __version__
from .config import Config
from .control.laws import law_class
from .control.laws.gains import declared_feedback
from .controller_state import block_spec
from .model import file_sha256, resolve_urdf

#: Distributions whose code decides the logged numbers (numba and its llvmlite compile the kernels,
#: pinocchio the dynamics) or how they are read and configured; ``replay --check`` compares bit for bit.
VERSIONED = ("numpy", "numba", "llvmlite", "pin", "python-can", "mcap", "pydantic")


@lru_cache(maxsize=1)
def package_versions() -> dict[str, str | None]:
    """The running Python's and :data:`VERSIONED`'s exact versions (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in VERSIONED:
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = None
    return out


def version_differences(logged: dict | None) -> list[str]:
    """``"numba 0.60.0 (logged) != 0.61.2 (here)"`` for each entry of ``logged`` that differs from the running one."""
    here = package_versions()
    return [f"{name} {was} (logged) != {here.get(name)} (here)"
            for name, was in (logged or {}).items() if here.get(name, was) != was]


def run_config_message(cfg: Config, law: str, gains: str, case: str | None, seed: int,
                       integrator: str | None, source: str, feedback: str | None = None) -> dict:
    """The fully resolved run description stored once per log (and per rotated file). ``feedback``:
    what the drives measured where the run overrode the config's ``bus.cia402.feedback`` (compare)."""
    law_class(law)  # a law outside the table cannot be replayed: refuse to log it
    urdf = resolve_urdf(cfg.robot.urdf)
    g = cfg.gains(gains)
    return {
        "software_version": __version__,
        "versions": dict(package_versions()),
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
        "feedback": feedback or declared_feedback(cfg.raw),     # the drives' bus.cia402.feedback
        "velocity_source": cfg.controller.velocity_source,
        "relaxation": cfg.controller.relaxation,
        "actuation_delay_ticks": int(cfg.controller.actuation_delay_ticks),
        "urdf_path": str(urdf),
        "urdf_sha256": file_sha256(urdf),
        "plant_errors": {"mass_scale": cfg.plant.mass_scale.tolist(),
                         "inertia_scale": cfg.plant.inertia_scale.tolist()},
        "initial_observer": {"z2": [0.0] * 6, "z3": [0.0] * 6},
        # the rows each file's resume carries by name: the controller's persistent rows, then the law's
        "state_block": block_spec(law),
    }
