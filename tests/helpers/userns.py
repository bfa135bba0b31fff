"""Tests that need unprivileged mount namespaces (``unshare -rm``): a tmpfs of their own."""

from __future__ import annotations

import shutil
import subprocess

import pytest


def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode == 0


needs_userns = pytest.mark.skipif(not _unshare_works(),
                                  reason="unprivileged mount namespaces (unshare -rm) unavailable")
