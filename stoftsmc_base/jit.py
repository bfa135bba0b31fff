"""numba's ``njit`` for every compiled kernel of the project, with a cache folder that always works.

Kernels are compiled with ``cache=True``: once per machine, then loaded. numba caches next to
the source file; where that folder is read-only (an install under /usr, a service user, a
read-only root in a test guest) and no ``NUMBA_CACHE_DIR`` is set, the cache goes under the
temp folder instead of failing at import ("no locator available"). Set ``NUMBA_DISABLE_JIT=1``
to run the very same kernels as plain Python.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from numba import config as _numba_config

if TYPE_CHECKING:
    _F = TypeVar("_F", bound=Callable[..., Any])

    # numba's own njit is untyped: mypy would see every kernel as Any. Typed, it keeps the
    # kernel's own signature (the compiled dispatcher is called the same way).
    def njit(*, cache: bool = ..., nogil: bool = ...) -> Callable[[_F], _F]: ...
else:
    from numba import njit

__all__ = ["njit"]

_pkg = os.path.dirname(os.path.abspath(__file__))
_cache_here = os.path.join(_pkg, "__pycache__") if os.path.isdir(os.path.join(_pkg, "__pycache__")) else _pkg
# numba sets CACHE_DIR from the environment at import, out of mypy's sight.
if not _numba_config.CACHE_DIR and not os.access(_cache_here, os.W_OK):  # type: ignore[attr-defined]
    _numba_config.CACHE_DIR = os.path.join(  # type: ignore[attr-defined]
        tempfile.gettempdir(), f"stoftsmc-numba-cache-{os.getuid()}")
