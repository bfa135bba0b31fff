"""Entry point for the daemon: ``DriveMaster(bus_cfg, h)`` picks the protocol named in the config.

Adding a protocol = one module with a :class:`~stoftsmc_drivers.master_base.DriveMasterBase`
subclass (it maps the protocol's state reports into ``Feedback.enabled``/``fault`` and its
error, warning and heartbeat messages into drive events), one module with its config
section, and one line in :data:`PROTOCOLS` (kept in :mod:`.protocols`, which imports
nothing, so the config loader can read it); for the contract suite, a simulated far
side and one ``FAR_SIDES`` line in tests/helpers/drive_rig.py.
"""

from __future__ import annotations

import importlib

from stoftsmc_base.errors import ConfigError

from .bus_config import BusConfig
from .feedback import DriveEvent, EventKind, Feedback
from .master_base import DriveMasterBase
from .protocols import PROTOCOLS

# The contract's types and the table, re-exported for the daemon.
__all__ = ["PROTOCOLS", "DriveEvent", "DriveMaster", "DriveMasterBase", "EventKind", "Feedback", "protocol_class"]


def protocol_class(bus_cfg: BusConfig) -> type[DriveMasterBase]:
    if bus_cfg.protocol not in PROTOCOLS:
        raise ConfigError(f"bus.protocol: expected one of {', '.join(PROTOCOLS)}, got {bus_cfg.protocol!r}")
    module, name = PROTOCOLS[bus_cfg.protocol][:2]
    cls: type[DriveMasterBase] = getattr(importlib.import_module(module), name)
    return cls


def DriveMaster(bus_cfg: BusConfig, h: float) -> DriveMasterBase:  # named like a class: reads as one at call sites
    """The drive master for ``bus_cfg.protocol`` (CiA 402 by default), not yet open."""
    return protocol_class(bus_cfg)(bus_cfg, h)
