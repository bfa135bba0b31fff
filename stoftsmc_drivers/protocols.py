"""The drive-protocol table: name -> where its master and its config section live.

Strings, not imports, so the config loader can list the protocols and load one
protocol's (small) config schema without importing any protocol implementation.
Adding a protocol = its modules plus one line here.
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
