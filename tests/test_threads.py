"""Helper threads block the watchdog's SIGABRT, so the kernel hands it to the main thread (the loop)."""

from __future__ import annotations

import signal
import threading

from stoftsmc_base.threads import leave_signals_to_main


def test_a_helper_thread_blocks_sigabrt_and_the_main_thread_does_not():
    seen = {}

    def helper():
        leave_signals_to_main()
        seen["mask"] = signal.pthread_sigmask(signal.SIG_BLOCK, [])

    t = threading.Thread(target=helper)
    t.start()
    t.join()
    assert signal.SIGABRT in seen["mask"]
    assert signal.SIGABRT not in signal.pthread_sigmask(signal.SIG_BLOCK, [])


def _blocked(thread: threading.Thread) -> set[int]:
    """The signals ``thread`` blocks, read by the kernel (/proc/self/task/TID/status SigBlk)."""
    with open(f"/proc/self/task/{thread.native_id}/status") as fh:
        mask = int(next(ln for ln in fh if ln.startswith("SigBlk:")).split()[1], 16)
    return {n for n in range(1, 65) if mask >> (n - 1) & 1}


def test_the_masters_heartbeat_thread_leaves_sigabrt_to_the_main_thread(tmp_path):
    from tests.helpers.drive_rig import FAR_SIDES, TRANSPORTS, Rig

    rig = Rig(TRANSPORTS[0], FAR_SIDES[0], tmp_path)
    try:
        hb = next(t for t in threading.enumerate() if t.name == "stoftsmc-heartbeat")
        assert signal.SIGABRT in _blocked(hb)
        assert signal.SIGABRT not in _blocked(threading.main_thread())
    finally:
        rig.close()
