"""The drive-protocol table: name -> where its master and its config section live.

Strings, not imports, so the config loader can list the protocols and load one
protocol's (small) config schema without importing any protocol implementation.
Adding a protocol = its modules plus one line here; code outside the package (a plug-in, a
test) calls :func:`register_protocol` instead, as the law table's ``register``.
"""

from __future__ import annotations

from typing import NamedTuple


class Protocol(NamedTuple):
    module: str        # the DriveMasterBase subclass's module
    cls: str           # and its name
    options: str       # "module:Class" of the Section parsed from bus.<protocol name>


PROTOCOLS: dict[str, Protocol] = {
    "cia402": Protocol(
        "stoftsmc_drivers.cia402.drive_master", "Cia402Master", "stoftsmc_drivers.cia402.options:Cia402Options"
    ),
}


def register_protocol(name: str, module: str, cls: str, options: str) -> Protocol:
    """Add protocol ``name`` (master ``module.cls``, config section ``options`` = "module:Class").

    The config loader then accepts ``bus.protocol: <name>`` and a ``bus.<name>`` section; a name
    already taken by another entry is an error.
    """
    entry = Protocol(module, cls, options)
    if name in PROTOCOLS and PROTOCOLS[name] != entry:
        raise ValueError(f"drive protocol {name!r} is already registered ({PROTOCOLS[name].module})")
    PROTOCOLS[name] = entry
    return entry


def unregister_protocol(name: str) -> None:
    PROTOCOLS.pop(name, None)
