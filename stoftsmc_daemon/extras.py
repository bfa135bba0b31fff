"""Optional dependencies: which extra of the package brings which import, and the one-line error.

The daemon (``stoftsmc run``) imports none of these. Figures need ``[plots]``
(matplotlib), the gain theory of ``check-config`` and ``tune``
``[theory]`` (scipy), the UR5's meshes for a 3D view ``[meshes]``
(example-robot-data); ``[all]`` is the three.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from stoftsmc_base.errors import StoftsmcError

#: top-level module -> (distribution, extra)
EXTRAS = {
    "matplotlib": ("matplotlib", "plots"),
    "scipy": ("scipy", "theory"),
    "example_robot_data": ("example-robot-data", "meshes"),
}


class MissingExtra(StoftsmcError):
    """An optional dependency is not installed (exit 1: the input was fine, the install is not)."""


def need(module: str, what: str) -> ModuleType:
    """``import module`` for ``what`` (e.g. ``"--plots"``), or :class:`MissingExtra` in one line."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        dist, extra = EXTRAS[module.split(".")[0]]
        raise MissingExtra(f"{what} needs {dist}, which is not installed: pip install 'stoftsmc[{extra}]' "
                           f"({exc})") from None
