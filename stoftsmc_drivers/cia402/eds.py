"""Object dictionaries from device descriptions (CiA 306 EDS/DCF), read with the ``canopen`` library.

- :func:`resolve_eds`: a config's ``eds:`` value -> a file (a name in ``stoftsmc_drivers/eds/`` or a path); no canopen.
- :func:`import_eds`: the parsed ``canopen.ObjectDictionary`` (cached per file and node id).
- :func:`objects`: the simulated drive's runtime store, one :class:`Obj` per numeric entry, fresh
  values from the EDS defaults (its per-tick code reads and writes plain ints).
- :class:`OdServer`: canopen's SDO server (``LocalNode``, expedited and segmented transfers) over
  such a store, driven frame by frame: no network object, no thread, no notifier.

canopen is imported on first use only (the daemon's start and the simulated drive's set-up),
never by the per-tick path; the import costs ~0.2-0.7 s here (``python -X importtime -c
"import canopen"``, measured under load) and starts no thread.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

EDS_DIR = Path(__file__).resolve().parents[1] / "eds"
SIMDRIVE_EDS = "stoftsmc-simdrive.eds"

# CiA 301 data types with a fixed width -> struct code
_FMT = {0x01: "?", 0x02: "b", 0x03: "h", 0x04: "i", 0x05: "B", 0x06: "H", 0x07: "I", 0x15: "q", 0x1B: "Q"}


@dataclass
class Obj:
    """One numeric object of a drive's dictionary as the simulated drive keeps it."""

    fmt: str                 # struct code
    value: int
    writable: bool = True
    mappable: bool = False
    lo: int | None = None
    hi: int | None = None
    allowed: tuple[int, ...] | None = None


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


def objects(od: Any, allowed: dict[tuple[int, int], tuple[int, ...]] | None = None) -> dict[tuple[int, int], Obj]:
    """The numeric entries of ``od`` as fresh :class:`Obj`, at their DCF value or EDS default."""
    allowed = allowed or {}
    out: dict[tuple[int, int], Obj] = {}
    for key, var in variables(od):
        fmt = _FMT.get(var.data_type)
        if fmt is None:
            continue             # strings and domains: canopen's store keeps them (see OdServer)
        value = var.value if var.value is not None else var.default
        out[key] = Obj(fmt, int(value or 0), writable=var.writable, mappable=var.pdo_mappable,
                       lo=var.min, hi=var.max, allowed=allowed.get(key))
    return out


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


class _Outbox:
    """Stands in for canopen's Network: the server's frames are collected, not sent."""

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []

    def send_message(self, can_id: int, data: bytes | bytearray, remote: bool = False) -> None:
        self.frames.append((can_id, bytes(data)))


class OdServer:
    """canopen's SDO server for one node over the store ``objects``.

    Reads of a numeric object return ``objects[key].value``; a download is decoded and handed
    to ``on_write(index, sub, obj, value)``, which returns 0 (accepted: the caller stores it)
    or a CiA 301 abort code. Strings live in canopen's own store.
    """

    def __init__(self, node_id: int, od: Any, objects_: Callable[[], dict[tuple[int, int], Obj]],
                 on_write: Callable[..., int]) -> None:
        from canopen import LocalNode
        from canopen.sdo.exceptions import SdoAbortedError

        self._abort = SdoAbortedError
        self._objects = objects_
        self._on_write = on_write
        self.node: Any = LocalNode(node_id, od)
        self._keys = {key for key, _ in variables(od)}    # canopen answers any sub-index of a VAR
        self.node._write_callbacks.clear()      # canopen's own 0x1017 hook would start a heartbeat thread
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._write)
        self._out = _Outbox()
        self.node.sdo.network = self._out
        # its catch-all logs a traceback for a malformed request; the caller counts aborts itself
        logging.getLogger("canopen.sdo.server").setLevel(logging.CRITICAL)

    def reset(self, lo: int = 0x0000, hi: int = 0xFFFF) -> None:
        """Forget written strings of indices lo..hi (NMT reset node / communication)."""
        for index in [i for i in self.node.data_store if lo <= i <= hi]:
            del self.node.data_store[index]

    def request(self, data: bytes) -> list[tuple[int, bytes]]:
        """One SDO request (8 bytes) -> the response frames ``(cob_id, data)``."""
        sdo = self.node.sdo
        if data[0] & 0xE0 not in (0x00, 0x60):      # not a segment: an abort names this request's object
            sdo._index, sdo._subindex = struct.unpack_from("<HB", data, 1)
        elif sdo._index is None:
            sdo._index, sdo._subindex = 0, 0        # a segment before any transfer: abort names no object
        self._out.frames.clear()
        sdo.on_request(sdo.rx_cobid, data, 0.0)
        return list(self._out.frames)

    def _known(self, index: int, subindex: int) -> None:
        if (index, subindex) not in self._keys:
            raise self._abort(0x06090011)

    def _read(self, index: int, subindex: int, od: Any) -> int | None:
        self._known(index, subindex)
        obj = self._objects().get((index, subindex))
        return None if obj is None else obj.value

    def _write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        self._known(index, subindex)
        obj = self._objects().get((index, subindex))
        if obj is None:
            return
        value = struct.unpack("<" + obj.fmt, data)[0]
        code = self._on_write(index, subindex, obj, value)
        if code:
            raise self._abort(code)
