"""What the simulated drive's object dictionary accepts: its fresh contents, PDO mapping rules and SDO write checks.

Each check answers the way a CiA 301 drive does, with its abort code (0 = accepted). The
dictionary itself is the EDS's (``drivers/eds/stoftsmc-simdrive.eds``, read by
:mod:`stoftsmc_drivers.cia402.eds`); this module adds what the EDS format cannot state.
"""

from __future__ import annotations

import struct
from typing import Any

from ..bus_config import DriveConfig
from ..cia402 import eds
from ..cia402 import frames as c
from ..cia402.frames import NmtState
from . import clock as simclock
from . import od_server
from .od_server import Obj

OD = dict[tuple[int, int], Obj]
Key = tuple[int, int]
Pdo = tuple[struct.Struct, list[Key]]
# 0x1400/0x1800 sub2 values this drive supports: synchronous 0-240, event-driven 254/255.
_TRANSMISSION_TYPES = (*range(241), c.TRANSMISSION_EVENT_VENDOR, c.TRANSMISSION_EVENT_PROFILE)
# What the EDS format cannot state: the modes this drive has, the transmission types it supports.
_ALLOWED = {(c.OD_MODES_OF_OPERATION, 0): (0, c.MODE_CST), **simclock.SYNC_ALLOWED,
            **{(comm + k, 2): _TRANSMISSION_TYPES for comm in (c.OD_RPDO_COMM, c.OD_TPDO_COMM) for k in range(4)}}
ABORT_RANGE, ABORT_HIGH, ABORT_LOW = 0x06090030, 0x06090031, 0x06090032
ABORT_NOT_MAPPABLE, ABORT_PDO_LENGTH, ABORT_STATE = 0x06040041, 0x06040042, 0x08000022


def eds_of(node: int) -> Any:
    return eds.import_eds(str(eds.resolve_eds(eds.SIMDRIVE_EDS)), node)


def default_od(node: int, d: DriveConfig) -> OD:
    od = od_server.objects(eds_of(node), _ALLOWED)
    od[(c.OD_RATED_TORQUE, 0)].value = round(d.rated_torque * 1000)     # this drive's motor (config)
    return od


def _is_rpdo_map(map_index: int) -> bool:
    return c.OD_RPDO_MAP <= map_index < c.OD_RPDO_MAP + 0x200


def entry_ok(od: OD, entry: int, rx: bool) -> bool:
    """A mapping entry (index << 16 | sub << 8 | bits) names a mappable object of that size; an RPDO
    writes what it maps, so it maps only writable objects (a statusword in an RPDO is refused)."""
    obj = od.get((entry >> 16, (entry >> 8) & 0xFF))
    return (obj is not None and obj.mappable and struct.calcsize(obj.fmt) * 8 == entry & 0xFF
            and (obj.writable or not rx))


def pdo_map(od: OD, map_index: int) -> list[tuple[int, int]] | None:
    """The mapped (index, sub) list of a PDO, or None when an entry is not mappable."""
    out = []
    rx = _is_rpdo_map(map_index)
    for s in range(1, od[(map_index, 0)].value + 1):
        e = od[(map_index, s)].value
        if not entry_ok(od, e, rx):
            return None
        out.append((e >> 16, (e >> 8) & 0xFF))
    return out


def check_write(od: OD, nmt: NmtState, index: int, sub: int, obj: Obj, value: int) -> int:
    """0, or the abort code a drive answers an SDO download of ``value`` to (index, sub) with."""
    if simclock.check_sync_write(od, index):
        return simclock.check_sync_write(od, index)
    if obj.allowed is not None and value not in obj.allowed:
        return ABORT_RANGE
    if obj.lo is not None and value < obj.lo:
        return ABORT_LOW
    if obj.hi is not None and value > obj.hi:
        return ABORT_HIGH
    if not 0x1400 <= index <= 0x1BFF:
        return 0
    if nmt != NmtState.PRE_OPERATIONAL:
        return ABORT_STATE             # re-mapping only in pre-operational
    comm = index if index < 0x1600 or 0x1800 <= index < 0x1A00 else index - 0x200
    cob_valid = not od[(comm, 1)].value & c.COB_ID_INVALID
    if index in range(0x1600, 0x1800) or index in range(0x1A00, 0x1C00):
        if cob_valid:
            return ABORT_STATE         # CiA 301: map only while the PDO is disabled
        if sub == 0:
            saved = obj.value
            obj.value = value
            entries = pdo_map(od, index)
            total = sum(struct.calcsize(od[k].fmt) for k in entries or [])
            obj.value = saved
            if entries is None:
                return ABORT_NOT_MAPPABLE
            if total > 8:
                return ABORT_PDO_LENGTH
        elif value and not entry_ok(od, value, _is_rpdo_map(index)):
            return ABORT_NOT_MAPPABLE
    elif sub == 1 and cob_valid and not value & c.COB_ID_INVALID and value != od[(comm, 1)].value:
        return ABORT_RANGE             # COB-ID change while valid
    elif sub == 3 and cob_valid:
        return ABORT_RANGE             # CiA 301: inhibit time only while the PDO does not exist
    return 0


def compile_pdos(od: OD) -> tuple[dict[int, Pdo], dict[int, Pdo], list[tuple[int, struct.Struct, list[Key]]],
                                  list[tuple[int, struct.Struct, list[Key], float]]]:
    """The enabled PDOs: synchronous RPDOs and event-driven RPDOs (254/255: applied on reception)
    ``{cob_id: (Struct, keys)}``, synchronous TPDOs ``[(cob_id, Struct, keys)]``, event-driven TPDOs
    ``[(cob_id, Struct, keys, inhibit s)]``."""
    rpdos: dict[int, Pdo] = {}
    event_rpdos: dict[int, Pdo] = {}
    tpdos: list[tuple[int, struct.Struct, list[Key]]] = []
    event_tpdos: list[tuple[int, struct.Struct, list[Key], float]] = []
    for k in range(4):
        for comm, mp, rx in ((c.OD_RPDO_COMM + k, c.OD_RPDO_MAP + k, True),
                             (c.OD_TPDO_COMM + k, c.OD_TPDO_MAP + k, False)):
            cob = od[(comm, 1)].value
            ttype = od[(comm, 2)].value
            if cob & c.COB_ID_INVALID:
                continue
            keys = pdo_map(od, mp) or []
            st = struct.Struct("<" + "".join(od[x].fmt for x in keys))
            if rx:
                (rpdos if ttype <= 240 else event_rpdos)[cob & 0x7FF] = (st, keys)
            elif ttype <= 240:
                tpdos.append((cob & 0x7FF, st, keys))
            elif keys:
                event_tpdos.append((cob & 0x7FF, st, keys, od[(comm, 3)].value * c.TPDO_INHIBIT_UNIT_S))
    return rpdos, event_rpdos, tpdos, event_tpdos
