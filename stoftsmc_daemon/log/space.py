"""Disk space for the log folder: free bytes, and retention (oldest files deleted first).

Retention follows journald's ``SystemMaxUse=`` and ``MaxRetentionSec=``: files are
whole units, the oldest (by modification time, i.e. their last record) go first,
and the file being written is never deleted.
"""

from __future__ import annotations

import glob
import os
import time

from stoftsmc_base.errors import InputError


def free_bytes(directory: str) -> int:
    """Bytes an unprivileged process may still write on ``directory``'s file system."""
    st = os.statvfs(directory)
    return st.f_bavail * st.f_frsize


def check_start(directory: str, min_free_mb: float) -> None:
    """Refuse (InputError, exit 2) when ``directory`` has less than ``min_free_mb`` MB available."""
    try:
        free = free_bytes(directory)
    except OSError as exc:
        raise InputError(f"{directory}: cannot read free space ({exc.strerror})") from None
    if free < min_free_mb * 1e6:
        raise InputError(f"{directory}: {free / 1e6:.1f} MB free, log.min_free_mb needs {min_free_mb:g} MB; "
                         "free space or lower log.min_free_mb")


def prune(patterns: list[str], keep: str | None, max_total_mb: float | None, max_age_s: float | None,
          now: float | None = None) -> list[str]:
    """Delete the oldest files matching ``patterns`` (globs) until the limits hold; never ``keep``.

    Returns the deleted paths, oldest first. Files that vanish meanwhile are skipped.
    """
    if max_total_mb is None and max_age_s is None:
        return []
    now = time.time() if now is None else now
    files = []
    for path in sorted({p for pat in patterns for p in glob.glob(pat)}):
        try:
            st = os.stat(path)
        except OSError:
            continue
        files.append((st.st_mtime, path, st.st_size))
    files.sort()
    total = sum(size for _, _, size in files)
    deleted = []
    for mtime, path, size in files:
        if keep is not None and os.path.abspath(path) == os.path.abspath(keep):
            continue
        too_big = max_total_mb is not None and total > max_total_mb * 1e6
        too_old = max_age_s is not None and now - mtime > max_age_s
        if not (too_big or too_old):
            continue
        try:
            os.unlink(path)
        except OSError:
            continue
        total -= size
        deleted.append(path)
    return deleted
