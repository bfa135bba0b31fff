"""Message payloads: cycle records <-> CDR bytes, config/events <-> JSON bytes.

Cycle (``cdr``): 4-byte encapsulation header then the packed :data:`~.schema.RECORD_DTYPE`
row (816 bytes); all fields are 8 bytes wide, so no CDR padding exists and float64
values round-trip bitwise (NaN payloads too).

JSON (``json``): standard JSON, so non-finite floats are written as the strings
``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (the spellings Python's ``float()`` and
JavaScript's ``Number()`` both parse). Finite floats use ``repr`` and round-trip
exactly. :func:`json_loads` turns those strings back into floats only where the
schema says a number (``t``); elsewhere (config) they stay strings.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath

import numpy as np

from .schema import CDR_HEADER, RECORD_DTYPE, SCHEMA_VERSION, record_dtype

_CYCLE_SIZE = len(CDR_HEADER) + RECORD_DTYPE.itemsize
# A view of one payload: 4-byte header then the record, packed.
_PAYLOAD_DTYPE = np.dtype({"names": ["_cdr", "rec"], "formats": ["V4", RECORD_DTYPE], "offsets": [0, 4],
                           "itemsize": _CYCLE_SIZE})


def record_rows(rows: np.ndarray) -> np.ndarray:
    """``rows`` (RECORD_DTYPE, or ring rows, :func:`.schema.ring_dtype`, whose first fields are the
    record) as packed RECORD_DTYPE rows."""
    if rows.dtype == RECORD_DTYPE:
        return np.ascontiguousarray(rows)
    raw = np.ascontiguousarray(rows).view(np.uint8).reshape(len(rows), -1)[:, :RECORD_DTYPE.itemsize]
    return np.ascontiguousarray(raw).view(RECORD_DTYPE).reshape(len(rows))


def encode_cycles(rows: np.ndarray) -> list[bytes]:
    """CDR payloads for ``rows`` (shape (n,), dtype RECORD_DTYPE or schema.ring_dtype), one bytes object per row."""
    raw = record_rows(rows).tobytes()
    size = RECORD_DTYPE.itemsize
    return [CDR_HEADER + raw[i:i + size] for i in range(0, len(raw), size)]


def upgrade(rows: np.ndarray) -> np.ndarray:
    """Rows of an older record dtype as RECORD_DTYPE, the fields they lack NaN (bit for bit otherwise)."""
    if rows.dtype == RECORD_DTYPE:
        return rows
    out = np.zeros(len(rows), RECORD_DTYPE)
    for name in RECORD_DTYPE.names:
        if name in rows.dtype.names:
            out[name] = rows[name]
        else:
            out[name] = np.nan
    return out


def decode_cycles(payloads: list[bytes], version: int = SCHEMA_VERSION) -> np.ndarray:
    """Inverse of :func:`encode_cycles`: shape (n,) RECORD_DTYPE (an older ``version``'s rows with the
    fields it lacks NaN, :data:`.schema.ADDED_SINCE`). Raises ValueError on a foreign payload."""
    if not payloads:
        return np.zeros(0, RECORD_DTYPE)
    rec = record_dtype(version)
    size = len(CDR_HEADER) + rec.itemsize
    blob = b"".join(payloads)
    if len(blob) != size * len(payloads):
        bad = next(len(p) for p in payloads if len(p) != size)
        raise ValueError(f"cycle payload of {bad} bytes, expected {size}")
    view = _PAYLOAD_DTYPE if rec == RECORD_DTYPE else np.dtype(
        {"names": ["_cdr", "rec"], "formats": ["V4", rec], "offsets": [0, 4], "itemsize": size})
    arr = np.frombuffer(blob, view)
    if not (arr["_cdr"] == np.void(CDR_HEADER)).all():
        raise ValueError("cycle payload is not little-endian CDR")
    return upgrade(arr["rec"].copy())


def _jsonable(obj):
    """Plain JSON types for ``obj``: numpy -> lists/scalars, paths -> str, non-finite floats -> strings."""
    if isinstance(obj, float) or isinstance(obj, np.floating):
        x = float(obj)
        if math.isfinite(x):
            return x
        return "NaN" if x != x else ("Infinity" if x > 0 else "-Infinity")
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, str) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in (obj.tolist() if isinstance(obj, np.ndarray) else obj)]
    if isinstance(obj, PurePath):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} in the log config/events: {obj!r:.60}")


def json_dumps(obj) -> bytes:
    """Standard (NaN-free) compact JSON bytes of ``obj``; raises TypeError for unstorable values."""
    return json.dumps(_jsonable(obj), separators=(",", ":"), allow_nan=False).encode()


def json_loads(data: bytes) -> dict:
    """Parse one JSON payload; an event's ``t`` string ("NaN", ...) becomes a float again."""
    obj = json.loads(data)
    if isinstance(obj, dict) and isinstance(obj.get("t"), str):
        obj["t"] = float(obj["t"])
    return obj
