"""Compile, on the host, the numba kernels the vcan guest's processes run, into the guest's cache.

Run by the suite's conftest before the QEMU guest boots, with the guest's numba settings:
``NUMBA_CACHE_DIR`` the guest's cache and ``NUMBA_CPU_NAME=generic``, which the guest uses too
(scripts/vcan/run-in-guest.sh). numba keys a cached kernel on the CPU it was compiled for; the
guest's emulated CPU is not the host's, so without a common generic target every guest process
compiled its kernels itself under TCG: about 3 minutes of the first contract test with one host
core busy (measured: its simulated drive's cyclic and driver kernels, 03:35-03:38), and the
daemon's law kernels again in the daemon tests. Here they take seconds.

What is compiled: every kernel the daemon's loop warms up, the hold reference the daemon starts
with (the offline runs below never hold, so without it the guest compiled that one itself), the
simulated drive's cyclic and driver kernels, and the offline plant with the guest daemon tests'
config (the simulated drive's plant is the same code). A kernel this misses is compiled in the guest
as before: slower, not wrong.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path


def main() -> int:
    if os.environ.get("NUMBA_CPU_NAME") != "generic" or not os.environ.get("NUMBA_CACHE_DIR"):
        print("guest_kernels: expected NUMBA_CPU_NAME=generic and NUMBA_CACHE_DIR (the guest's cache)",
              file=sys.stderr)
        return 2
    import numpy as np

    from stoftsmc_daemon.cli import main as stoftsmc
    from stoftsmc_daemon.reference.kinds import Hold
    from stoftsmc_daemon.warm_up import warm_up_all
    from stoftsmc_drivers.cia402 import rt_kernels
    from stoftsmc_drivers.sim import cyclic_kernels
    from tests.helpers.daemon_run import SLOW_GUEST_HOLD, daemon_config

    warm_up_all()
    Hold(np.zeros(6)).sample(0.0, np.empty(6), np.empty(6), np.empty(6))
    cyclic_kernels.warm_up()
    rt_kernels.warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        for name, overrides in (("demo", {}), ("guest", SLOW_GUEST_HOLD)):
            cfg = daemon_config(Path(tmp), h=0.1, name=f"{name}.yaml", **overrides)
            with contextlib.redirect_stdout(io.StringIO()):
                code = stoftsmc(["sim", "--config", str(cfg), "--duration", "0.2"])
            if code != 0:
                print(f"guest_kernels: stoftsmc sim --config {cfg} exited {code}", file=sys.stderr)
                return code
    return 0


if __name__ == "__main__":
    sys.exit(main())
