"""Object dictionaries from device descriptions (CiA 306 EDS/DCF), read with the ``canopen`` library.

- :func:`resolve_eds`: a config's ``eds:`` value -> a file (a name in ``stoftsmc_drivers/eds/`` or a path); no canopen.
- :func:`import_eds`: the parsed ``canopen.ObjectDictionary`` (cached per file and node id).
- :func:`variables`, :func:`dcf_values`, :func:`encode`: its entries, DCF values and raw encodings.

The simulated drive's runtime store and SDO server over it are :mod:`stoftsmc_drivers.sim.od_server`.

canopen is imported on first use only (the daemon's start and the simulated drive's set-up),
never by the per-tick path; the import costs ~0.2-0.7 s here (``python -X importtime -c
"import canopen"``, measured under load) and starts no thread.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from functools import cache
from pathlib import Path
from typing import Any

EDS_DIR = Path(__file__).resolve().parents[1] / "eds"
SIMDRIVE_EDS = "stoftsmc-simdrive.eds"

# CiA 301 data types with a fixed width -> struct code
FMT = {0x01: "?", 0x02: "b", 0x03: "h", 0x04: "i", 0x05: "B", 0x06: "H", 0x07: "I", 0x15: "q", 0x1B: "Q"}


def eds_choices() -> list[str]:
    return sorted(p.name for p in EDS_DIR.glob("*.[ed][dc][sf]"))


def resolve_eds(name: str) -> Path:
    """A file name in ``stoftsmc_drivers/eds/`` (e.g. ``stoftsmc-simdrive.eds``) or a path; ValueError if
    neither exists."""
    for path in ((EDS_DIR / name) if "/" not in name else None, Path(name).expanduser()):
        if path is not None and path.is_file():
            return path.resolve()
    raise ValueError(f"no EDS/DCF file {name!r} (a path, or one of {', '.join(eds_choices())})")


@cache
def import_eds(path: str, node_id: int) -> Any:
    """``canopen.import_od`` of one file for one node (``$NODEID`` resolved); cached, treat as read-only."""
    import canopen

    try:
        return canopen.import_od(path, node_id=node_id)
    except Exception as exc:     # configparser, ValueError, KeyError: canopen raises what its parser raises
        raise ValueError(f"{path}: not a readable EDS/DCF ({type(exc).__name__}: {exc})") from None


def variables(od: Any) -> Iterator[tuple[tuple[int, int], Any]]:
    """Every (index, sub) -> ODVariable of a dictionary (records and arrays flattened)."""
    from canopen import objectdictionary as cod

    for index in sorted(od.indices if hasattr(od, "indices") else od.keys()):
        obj = od[index]
        if isinstance(obj, cod.ODVariable):
            yield (index, 0), obj
        else:
            for sub in sorted(obj.subindices):
                yield (index, sub), obj[sub]


def dcf_values(od: Any) -> list[tuple[int, int, object]]:
    """``(index, sub, value)`` of every writable entry with a DCF ``ParameterValue`` (an EDS has none)."""
    return [(i, s, var.value) for (i, s), var in variables(od) if var.value is not None and var.writable]


def encode(od: Any, index: int, sub: int, value: object) -> bytes:
    """``value`` as the object's bytes per the dictionary; ValueError naming what is wrong."""
    from canopen import objectdictionary as cod

    try:
        var = od.get_variable(index, sub)
    except (KeyError, TypeError):
        var = None
    if var is None:
        raise ValueError(f"0x{index:04X}:{sub:02X} is not in the drive's EDS/DCF")
    if not var.writable:
        raise ValueError(f"0x{index:04X}:{sub:02X} ({var.name}) is read-only")
    if var.data_type in cod.NUMBER_TYPES:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ValueError(f"0x{index:04X}:{sub:02X} ({var.name}) expects a number, got {value!r}")
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            raise ValueError(f"0x{index:04X}:{sub:02X} ({var.name}) expects {var.min}..{var.max}, got {value}")
    elif not isinstance(value, str) and var.data_type in (cod.VISIBLE_STRING, cod.UNICODE_STRING):
        raise ValueError(f"0x{index:04X}:{sub:02X} ({var.name}) expects a string, got {value!r}")
    try:
        raw: bytes = var.encode_raw(value)
        return raw
    except (struct.error, ValueError, TypeError) as exc:
        raise ValueError(f"0x{index:04X}:{sub:02X} ({var.name}): cannot encode {value!r} ({exc})") from None
