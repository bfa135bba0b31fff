"""The SDO writes that put one drive into cyclic synchronous torque with our PDO layout.

TPDO1 (position + velocity) every SYNC; TPDO2 (statusword) event-driven with
an inhibit time (``bus.cia402.statusword: on_change``) or every SYNC (``every_sync``);
TPDO3 (0x60E4:01, the motor encoder) every SYNC with ``bus.cia402.feedback: dual`` (unless
``motor_position_pdo: false``), off otherwise; see :mod:`stoftsmc_drivers.cia402.frames`.

:func:`setup_writes` is the single source of truth for configuration: the
master sends exactly this list, the simulated drive's object dictionary
accepts exactly these objects, and the vcan test compares the bus against it.
Order follows CiA 301 §7.4.8.2 for PDO re-mapping: disable the PDO (COB-ID bit
31), clear the mapping count, write the entries, set the count, re-enable.

:func:`vendor_writes` is the configured rest (``bus.cia402``: a DCF's values, the ``sdo:``
lists), typed and checked by the drive's EDS/DCF; the master sends them first.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

from ..bus_config import BusConfig, DriveConfig
from ..units import JointScaling
from . import frames as c

if TYPE_CHECKING:
    from .options import Cia402Options

# Reactions when things go wrong, chosen for an arm that hangs under gravity:
# losing the master (heartbeat consumer 0x1016 timeout) is treated as a fault
# (0x6007 = 1 "fault signal") so the drive runs its fault reaction; the fault
# reaction and quick stop both ramp torque down on the quick-stop ramp
# (0x605E = 2, 0x605A = 2) and then drop to Switch On Disabled, where the
# holding brakes engage.
ABORT_CONNECTION_FAULT = 1
QUICK_STOP_RAMP_THEN_DISABLE = 2
FAULT_REACTION_QUICK_STOP_RAMP = 2


@dataclass(frozen=True)
class SdoWrite:
    """One expedited SDO download: object ``index:sub`` := ``value`` packed as ``fmt`` (struct code)."""

    index: int
    sub: int
    fmt: str
    value: int
    why: str

    @property
    def data(self) -> bytes:
        return struct.pack("<" + self.fmt, self.value)

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X} = {self.value:#x} ({self.why})"


@dataclass(frozen=True)
class ObjectWrite:
    """One configured SDO download, already encoded by the drive's EDS/DCF (any length)."""

    index: int
    sub: int
    data: bytes
    why: str

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X} = {self.data.hex(' ')} ({self.why})"


def cia402_options(bus: BusConfig) -> Cia402Options:
    """``bus.options``: the CiA 402 master's options (``bus.cia402``), typed."""
    return cast("Cia402Options", bus.options)


def vendor_writes(drive: DriveConfig, bus: BusConfig) -> list[ObjectWrite]:
    """The DCF values and ``sdo:`` entries of one drive; ConfigError naming the key if the file refuses one."""
    from stoftsmc_base.errors import ConfigError

    from . import eds

    opts = cia402_options(bus)
    name = opts.drive_eds(drive.joint)
    key = f"bus.cia402.drives.{drive.joint}.eds" if name != opts.eds else "bus.cia402.eds"
    try:
        path = eds.resolve_eds(name)
        od = eds.import_eds(str(path), drive.node_id)
    except ValueError as exc:
        raise ConfigError(f"{key}: {exc}") from None
    out = []
    for index, sub, value in eds.dcf_values(od):
        out.append(ObjectWrite(index, sub, eds.encode(od, index, sub, value), f"{path.name} ParameterValue"))
    for where, e in opts.drive_sdo(drive.joint):
        try:
            out.append(ObjectWrite(e.index, e.sub, eds.encode(od, e.index, e.sub, e.value), where))
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc} (joint {drive.joint}, {path.name})") from None
    return out


def _pdo(comm: int, mapidx: int, cob_id: int, entries: tuple[int, ...], name: str,
         transmission: int = c.TRANSMISSION_EVERY_SYNC, inhibit: int | None = None) -> list[SdoWrite]:
    out = [SdoWrite(comm, 1, "I", c.COB_ID_INVALID | cob_id, f"{name} off while re-mapping"),
           SdoWrite(mapidx, 0, "B", 0, f"{name} mapping count 0")]
    out += [SdoWrite(mapidx, i + 1, "I", e, f"{name} entry {i + 1}") for i, e in enumerate(entries)]
    out += [SdoWrite(mapidx, 0, "B", len(entries), f"{name} mapping count")]
    if transmission == c.TRANSMISSION_EVERY_SYNC:
        out.append(SdoWrite(comm, 2, "B", transmission, f"{name} every SYNC"))
    else:
        out.append(SdoWrite(comm, 2, "B", transmission, f"{name} event-driven (on change)"))
    if inhibit is not None:
        # CiA 301: the inhibit time may only be written while the PDO is off
        out.append(SdoWrite(comm, 3, "H", inhibit, f"{name} inhibit time, 100 us"))
    out.append(SdoWrite(comm, 1, "I", cob_id, f"{name} on"))
    return out


def dual_encoder(bus: BusConfig) -> bool:
    """The drives report the motor encoder too, 0x60E4:01 in TPDO3: ``bus.cia402.feedback: dual``
    with ``motor_position_pdo`` (the default)."""
    opts = cia402_options(bus)
    return bool(opts.feedback == "dual" and opts.motor_position_pdo)


def statusword_inhibit(bus: BusConfig) -> int:
    """0x1801:03 of the event-driven TPDO2 in units of 100 µs."""
    inhibit_ms: float = cia402_options(bus).statusword_inhibit_ms
    return round(inhibit_ms * 10)


def setup_writes(drive: DriveConfig, bus: BusConfig) -> list[SdoWrite]:
    """All writes for one drive, in the order they go on the bus."""
    n = drive.node_id
    s = JointScaling.from_drive(drive)
    w = [
        SdoWrite(c.OD_MODES_OF_OPERATION, 0, "b", c.MODE_CST, "cyclic synchronous torque"),
        SdoWrite(c.OD_RATED_TORQUE, 0, "I", round(drive.rated_torque * 1000), "rated torque, mN·m"),
        SdoWrite(c.OD_MAX_TORQUE, 0, "H", s.max_torque_permille, "max torque ‰ = current limit"),
        SdoWrite(c.OD_ABORT_CONNECTION, 0, "h", ABORT_CONNECTION_FAULT, "master lost -> fault"),
        SdoWrite(c.OD_QUICK_STOP_OPTION, 0, "h", QUICK_STOP_RAMP_THEN_DISABLE, "quick stop ramp"),
        SdoWrite(c.OD_FAULT_REACTION, 0, "h", FAULT_REACTION_QUICK_STOP_RAMP, "fault -> quick stop ramp"),
    ]
    # Drives ship with default PDOs enabled; any left on would add frames the bus budget does not count.
    for k, base in ((1, c.RPDO2_BASE), (2, c.RPDO3_BASE), (3, c.RPDO4_BASE)):
        w.append(SdoWrite(c.OD_RPDO_COMM + k, 1, "I", c.COB_ID_INVALID | (base + n), f"RPDO{k + 1} off"))
    dual = dual_encoder(bus)
    for k, base in ((2, c.TPDO3_BASE), (3, c.TPDO4_BASE))[1 if dual else 0:]:
        w.append(SdoWrite(c.OD_TPDO_COMM + k, 1, "I", c.COB_ID_INVALID | (base + n), f"TPDO{k + 1} off"))
    w += _pdo(c.OD_RPDO_COMM, c.OD_RPDO_MAP, c.RPDO1_BASE + n, c.RPDO1_MAP, "RPDO1")
    w += _pdo(c.OD_TPDO_COMM, c.OD_TPDO_MAP, c.TPDO1_BASE + n, c.TPDO1_MAP, "TPDO1")
    if cia402_options(bus).statusword == "every_sync":
        w += _pdo(c.OD_TPDO_COMM + 1, c.OD_TPDO_MAP + 1, c.TPDO2_BASE + n, c.TPDO2_MAP, "TPDO2")
    else:
        w += _pdo(c.OD_TPDO_COMM + 1, c.OD_TPDO_MAP + 1, c.TPDO2_BASE + n, c.TPDO2_MAP, "TPDO2",
                  transmission=c.TRANSMISSION_EVENT_PROFILE, inhibit=statusword_inhibit(bus))
    if dual:
        w += _pdo(c.OD_TPDO_COMM + 2, c.OD_TPDO_MAP + 2, c.TPDO3_BASE + n, c.TPDO3_MAP, "TPDO3")
    # Heartbeat last: once the consumer is armed the drive expects the master to keep talking.
    w += [
        SdoWrite(c.OD_HEARTBEAT_PRODUCER, 0, "H", bus.heartbeat_producer_ms, "heartbeat producer, ms"),
        SdoWrite(c.OD_HEARTBEAT_CONSUMER, 1, "I", (bus.master_node_id << 16) | bus.heartbeat_consumer_ms,
                 "watch the master's heartbeat"),
    ]
    return w
