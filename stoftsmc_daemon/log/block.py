"""The compact level's ``/stoftsmc/block`` payload: many ticks of :data:`~.schema.COMPACT_FIELDS`, lossless.

Why it is small: float64 mantissas of noisy signals do not compress, but a 1 kHz
signal's bit pattern, read as an integer, changes little from tick to tick. Per
column (one joint of one field) the block stores the bit patterns' differences of
order 0, 1 or 2 (whichever is smallest for this block), zigzag-coded, with the
bytes of equal significance side by side (byte shuffle); the MCAP chunk's zstd
then squeezes the many leading zero bytes. All arithmetic is modulo 2^64 on the
bit patterns, so decoding (cumulative sums) gives back every bit: NaN payloads,
-0.0 and subnormals included.

Payload (CDR, little endian): 4-byte encapsulation header, ``int64 first_tick``,
``uint32 count``, ``uint32 n`` then ``n`` bytes: one order byte per column, then
the shuffled residuals, column after column.
"""

from __future__ import annotations

import struct

import numpy as np

from .schema import CDR_HEADER, COMPACT_FIELDS, RECORD_DTYPE, SCHEMA_VERSION, compact_fields


def _cols(fields: tuple[str, ...]) -> list[tuple[str, int]]:
    return [(name, int(np.prod(RECORD_DTYPE.fields[name][0].shape) or 1)) for name in fields]


_COLS = _cols(COMPACT_FIELDS)
N_COLS = sum(w for _, w in _COLS)
_HEAD = struct.Struct("<qII")


def _columns(rows: np.ndarray) -> np.ndarray:
    """(count, N_COLS) uint64 bit patterns of the compact fields."""
    n = len(rows)
    return np.concatenate([np.ascontiguousarray(rows[name]).view(np.uint64).reshape(n, w) for name, w in _COLS],
                          axis=1)


def _diff(x: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[1:] -= x[:-1]  # uint64: modulo 2^64, exactly invertible by a cumulative sum
    return out


def _zigzag(r: np.ndarray) -> np.ndarray:
    s = r.view(np.int64)
    return ((s << 1) ^ (s >> 63)).view(np.uint64)


def _unzigzag(z: np.ndarray) -> np.ndarray:
    return ((z >> np.uint64(1)) ^ (np.uint64(0) - (z & np.uint64(1)))).astype(np.uint64)


def encode_block(rows: np.ndarray) -> bytes:
    """CDR payload for ``rows`` (shape (n,) with the compact fields, n >= 1, ticks in order)."""
    x = _columns(rows)
    cands = [x, _diff(x)]
    cands.append(_diff(cands[1]))
    zs = [_zigzag(c) for c in cands]
    # cost ~ significant bits of each residual, summed per column
    cost = np.stack([np.log2(z.astype(np.float64) + 1.0).sum(axis=0) for z in zs])
    order = cost.argmin(axis=0).astype(np.uint8)
    chosen = np.stack(zs)[order, :, np.arange(N_COLS)]  # (N_COLS, count)
    shuffled = np.ascontiguousarray(chosen).view(np.uint8).reshape(N_COLS, len(rows), 8).transpose(0, 2, 1)
    data = order.tobytes() + np.ascontiguousarray(shuffled).tobytes()
    return CDR_HEADER + _HEAD.pack(int(rows["tick"][0]), len(rows), len(data)) + data


def decode_block(payload: bytes, version: int = SCHEMA_VERSION) -> np.ndarray:
    """Inverse of :func:`encode_block`: shape (count,) RECORD_DTYPE, derived fields NaN (and the fields an
    older ``version``'s block lacks, :data:`.schema.ADDED_SINCE`). ValueError if foreign."""
    cols = _COLS if version == SCHEMA_VERSION else _cols(compact_fields(version))
    n_cols = sum(w for _, w in cols)
    if payload[:4] != CDR_HEADER or len(payload) < 4 + _HEAD.size:
        raise ValueError("block payload is not little-endian CDR")
    _, count, n = _HEAD.unpack_from(payload, 4)
    body = memoryview(payload)[4 + _HEAD.size:]
    if n != len(body) or n != n_cols + n_cols * 8 * count:
        raise ValueError(f"block of {len(body)} bytes does not hold {count} ticks of {n_cols} columns")
    order = np.frombuffer(body[:n_cols], np.uint8)
    z = np.frombuffer(body[n_cols:], np.uint8).reshape(n_cols, 8, count).transpose(0, 2, 1)
    r = np.ascontiguousarray(z).view(np.uint64).reshape(n_cols, count)
    x = _unzigzag(r)
    for o in (1, 2):
        sel = order >= o
        if sel.any():
            x[sel] = np.cumsum(x[sel], axis=1, dtype=np.uint64)
    out = np.zeros(count, RECORD_DTYPE)
    stored = {name for name, _ in cols}
    for name in RECORD_DTYPE.names:
        if name not in stored:
            out[name] = np.nan
    col = 0
    for name, w in cols:
        out[name] = x[col:col + w].T.copy().view(RECORD_DTYPE.fields[name][0].base).reshape(out[name].shape)
        col += w
    return out
