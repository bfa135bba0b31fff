"""How one tick becomes one ``/stoftsmc/cycle`` record (fields per :mod:`.schema`).

The daemon's tick and the offline simulator both fill records with it.
"""

from __future__ import annotations

import numpy as np

from .schema import FLAG_RATE_LIMITED_SHIFT


def fill_record(rec, k: int, h: float, q, refs, out, current=None, d_true=None, flags_extra: int = 0,
                q_true=None, q_motor=None) -> None:
    """Copy one tick into the logger's preallocated record (fields per stoftsmc_daemon.log.schema)."""
    rec["tick"] = k
    rec["t"] = k * h
    rec["q"] = q
    rec["v"] = out.v
    rec["q_ref"], rec["v_ref"], rec["a_ref"] = refs
    rec["e1"] = out.e1
    rec["e2"] = out.e2
    rec["s"] = out.s
    rec["z2"] = out.z2
    rec["z3"] = out.z3
    rec["tau_cmd"] = out.tau_cmd
    rec["tau"] = out.tau
    rec["current"] = np.nan if current is None else current
    rec["flags"] = out.saturated | (out.rate_limited << FLAG_RATE_LIMITED_SHIFT) | flags_extra
    rec["d_true"] = np.nan if d_true is None else d_true
    rec["q_true"] = np.nan if q_true is None else q_true
    rec["q_motor"] = np.nan if q_motor is None else q_motor
