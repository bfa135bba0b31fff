"""A small real file system for a test to fill: a real tmpfs mount as root, else a private mount namespace
(``unshare -rm``); tests skip only where neither is possible, and say so."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest


def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0


def _tmpfs_way() -> str | None:
    """How this host gives a test a small real file system: "mount" (root: a real tmpfs mount, whose
    processes keep their real-time priority; e.g. CI where user namespaces are off), "unshare" (a
    private mount namespace, no root needed), or None. ``STOFTSMC_TEST_TMPFS=unshare`` prefers unshare."""
    root = os.geteuid() == 0 and shutil.which("mount") is not None
    if root and os.environ.get("STOFTSMC_TEST_TMPFS") != "unshare":
        return "mount"
    if _unshare_works():
        return "unshare"
    return "mount" if root else None


needs_tmpfs = pytest.mark.skipif(_tmpfs_way() is None, reason="neither unprivileged mount namespaces (unshare -rm) "
                                 "nor root to mount a tmpfs: no small file system to fill on this host")


def run_on_tmpfs(fs, size: str, cmd: str, **kw) -> subprocess.CompletedProcess:
    """The shell command ``cmd`` with a fresh tmpfs of ``size`` (e.g. "2m") mounted on folder ``fs``."""
    kw = {"capture_output": True, "text": True, "timeout": 300, **kw}
    if _tmpfs_way() == "unshare":
        return subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size={size} tmpfs {fs} && {cmd}"],
                              **kw)
    subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(fs)], check=True)
    try:
        return subprocess.run(["sh", "-c", cmd], **kw)
    finally:
        subprocess.run(["umount", "-l", str(fs)], check=False)
