"""Records and compact blocks as an older log schema wrote them (for the readers' upgrade tests)."""

from __future__ import annotations

import numpy as np

from stoftsmc_daemon.log import block, codec, schema


def old_rows(version: int, n: int, seed: int) -> np.ndarray:
    """``n`` records of schema ``version`` (its own dtype), every field random integers, tick 0..n-1."""
    rows = np.zeros(n, schema.record_dtype(version))
    rng = np.random.default_rng(seed)
    for name in rows.dtype.names:
        rows[name] = rng.integers(-10**6, 10**6, size=rows[name].shape)
    rows["tick"] = np.arange(n)
    return rows


def old_block(rows: np.ndarray, version: int, monkeypatch) -> bytes:
    """A compact block of ``rows`` (schema ``version``) encoded as that version did: without the columns it lacked."""
    cols = [(c, w) for c, w in block._COLS if c in schema.compact_fields(version)]
    monkeypatch.setattr(block, "_COLS", cols)
    monkeypatch.setattr(block, "N_COLS", sum(w for _, w in cols))
    payload = block.encode_block(codec.upgrade(rows))
    monkeypatch.undo()
    return payload
