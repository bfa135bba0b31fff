"""The simulated arm (:class:`Plant`) and its config section (:class:`PlantConfig`).

``Plant`` is imported lazily so that loading a config (which needs only
``PlantConfig``) does not import pinocchio and numba.
"""

from __future__ import annotations

from .plant_config import PROFILES, PlantConfig

__all__ = ["GRAVITY", "PROFILES", "Plant", "PlantConfig"]


def __getattr__(name: str):
    if name in ("Plant", "GRAVITY"):
        from . import core

        return getattr(core, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
