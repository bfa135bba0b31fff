"""numba's ``njit`` for every compiled kernel of the project, with a cache folder that always works.

Kernels are compiled with ``cache=True``: once per machine and version of the kernels' sources,
then loaded. The cache goes under ``NUMBA_CACHE_DIR`` when set, else ``.numba-cache/`` beside the
packages, or the temp folder where that is read-only (an install under /usr, a service user, a
read-only root in a test guest), in a subfolder per digest of the kernels' sources
(:func:`kernel_sources_digest`). Set ``NUMBA_DISABLE_JIT=1``
to run the very same kernels as plain Python.
"""

from __future__ import annotations

import hashlib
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
_ROOT = os.path.dirname(_pkg)            # the folder of stoftsmc_base, stoftsmc_daemon, stoftsmc_drivers
_PACKAGES = ("stoftsmc_base", "stoftsmc_daemon", "stoftsmc_drivers")


def kernel_sources_digest(root: str = _ROOT) -> str:
    """16 hex digits of sha256 over every module of the project that compiles kernels (its path and
    text hold ``njit``), in path order.

    numba keys a cached kernel on its own file's time stamp only. A kernel that reads another
    module's constants or calls its kernels (elastic_kernels reads law_kernels' row numbers) was
    loaded stale after that other file changed (a checkout updated by ``git pull``: measured, the
    elastic law ran on the old row layout and faulted). So the cache lives in one folder per digest
    of all of them; a kernel's globals must come from such modules.
    """
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for dirpath, dirnames, files in os.walk(os.path.join(root, pkg)):
            dirnames.sort()
            for name in sorted(files):
                if not name.endswith(".py"):
                    continue
                path = os.path.join(dirpath, name)
                with open(path, "rb") as fh:
                    text = fh.read()
                if b"njit" in text:
                    h.update(os.path.relpath(path, root).encode() + b"\0" + text + b"\0")
    return h.hexdigest()[:16]


# numba sets CACHE_DIR from the environment (NUMBA_CACHE_DIR) at import, out of mypy's sight. Without
# it the cache goes beside the sources when that folder is writable, else under the temp folder.
_base = _numba_config.CACHE_DIR or (  # type: ignore[attr-defined]
    os.path.join(_ROOT, ".numba-cache") if os.access(_ROOT, os.W_OK) and os.access(_pkg, os.W_OK)
    else os.path.join(tempfile.gettempdir(), f"stoftsmc-numba-cache-{os.getuid()}"))
_numba_config.CACHE_DIR = os.path.join(_base, f"kernels-{kernel_sources_digest()}")  # type: ignore[attr-defined]
