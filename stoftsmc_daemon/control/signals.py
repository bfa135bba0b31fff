"""Elementwise sign and sig^a (the paper's Notations, Section 1).

``sig^a(x) = |x|^a · sign(x)`` elementwise with ``sign(0) = 0``. Each function
writes into ``out`` (and ``work`` for a scratch vector) so the control tick
allocates nothing; called without them they return fresh arrays.
"""

from __future__ import annotations

import numpy as np


def sign(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``sign(x)`` with ``sign(0) = 0`` (numpy's convention already)."""
    return np.sign(x, out=out)


def sig(x: np.ndarray, a: float, out: np.ndarray | None = None, work: np.ndarray | None = None) -> np.ndarray:
    """``|x|^a · sign(x)``, ``(n,)``; ``sig^a(0) = 0`` for every ``a > 0``.

    ``copysign(|x|^a, x)`` gives ``-0.0`` at ``x = -0.0``, which equals zero.
    """
    if out is None:
        out = np.empty_like(x)
    if work is None:
        work = np.empty_like(x)
    np.abs(x, out=work)
    if a == 0.5:
        np.sqrt(work, out=work)  # sqrt is several times faster than power(·, 0.5)
    else:
        np.power(work, a, out=work)
    return np.copysign(work, x, out=out)
