"""The simulated drive's object dictionary: its runtime store and canopen's SDO server over it.

- :func:`objects`: the runtime store, one :class:`Obj` per numeric entry, fresh values from the
  EDS defaults (the drive's per-tick code reads and writes plain ints).
- :class:`OdServer`: canopen's SDO server (``LocalNode``, expedited and segmented transfers) over
  such a store, driven frame by frame: no network object, no thread, no notifier.

The EDS itself is read by :mod:`stoftsmc_drivers.cia402.eds` (canopen on first use only).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..cia402.eds import FMT, variables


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


def objects(od: Any, allowed: dict[tuple[int, int], tuple[int, ...]] | None = None) -> dict[tuple[int, int], Obj]:
    """The numeric entries of ``od`` as fresh :class:`Obj`, at their DCF value or EDS default."""
    allowed = allowed or {}
    out: dict[tuple[int, int], Obj] = {}
    for key, var in variables(od):
        fmt = FMT.get(var.data_type)
        if fmt is None:
            continue             # strings and domains: canopen's store keeps them (see OdServer)
        value = var.value if var.value is not None else var.default
        out[key] = Obj(fmt, int(value or 0), writable=var.writable, mappable=var.pdo_mappable,
                       lo=var.min, hi=var.max, allowed=allowed.get(key))
    return out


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
