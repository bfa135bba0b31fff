"""The kernels' cache folder follows their sources: numba keys a cached kernel on its own file's time
stamp only, so a kernel reading another module's constants was loaded stale after that module
changed. stoftsmc_base.jit puts the cache in a folder per digest of every kernel module."""

from __future__ import annotations

import os

from numba import config as numba_config

from stoftsmc_base import jit


def _tree(root, kernels: str, other: str) -> None:
    for pkg in ("stoftsmc_base", "stoftsmc_daemon", "stoftsmc_drivers"):
        os.makedirs(root / pkg / "sub", exist_ok=True)
    (root / "stoftsmc_daemon" / "sub" / "rows.py").write_text(kernels)
    (root / "stoftsmc_daemon" / "notes.py").write_text(other)


def test_the_digest_changes_with_any_kernel_module_and_only_with_them(tmp_path):
    _tree(tmp_path, "from stoftsmc_base.jit import njit\nA, B = range(2)\n", "x = 1\n")
    first = jit.kernel_sources_digest(str(tmp_path))
    assert len(first) == 16 and int(first, 16) >= 0
    (tmp_path / "stoftsmc_daemon" / "notes.py").write_text("x = 2\n")        # no kernel: same folder
    assert jit.kernel_sources_digest(str(tmp_path)) == first
    swapped = "from stoftsmc_base.jit import njit\nB, A = range(2)\n"        # a kernel module's rows renumbered
    (tmp_path / "stoftsmc_daemon" / "sub" / "rows.py").write_text(swapped)
    assert jit.kernel_sources_digest(str(tmp_path)) != first


def test_numba_caches_in_the_folder_of_this_checkouts_digest():
    assert os.path.basename(numba_config.CACHE_DIR) == f"kernels-{jit.kernel_sources_digest()}"
