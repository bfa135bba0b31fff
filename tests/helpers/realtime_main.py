"""A process as the daemon: its main thread is the loop (SCHED_FIFO 50, pinned to one CPU), then a helper
starts (the command port's server, the live view, the drive master's heartbeat thread, the drives' SDO
set-up). What policy,
priority and CPUs each of its threads ends at, read by the kernel."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

# argv: which helper, realtime.helper_priority. Prints one JSON line.
SCRIPT = r"""
import json, os, sys, tempfile, threading, time, types
from stoftsmc_daemon.loop import setup_realtime
before = sorted(os.sched_getaffinity(0))
try:                          # the one cause of a skip: no privilege for a real-time policy
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
except PermissionError:
    print(json.dumps({"not_permitted": True}))
    sys.exit(0)
os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
older = set(map(int, os.listdir("/proc/self/task")))   # e.g. the BLAS pool numpy started: not the daemon's helpers
refused = setup_realtime(50, {before[0]}, False, helper_priority=int(sys.argv[2]))
main = threading.main_thread().native_id
def where(t):
    return [os.sched_getscheduler(t), os.sched_getparam(t).sched_priority, sorted(os.sched_getaffinity(t))]
def helpers_now():
    return {t: where(t) for t in map(int, os.listdir("/proc/self/task")) if t != main and t not in older}
snapshot = None
if sys.argv[1] == "sdo-setup":       # the set-up's threads (one per drive, one receiver) live only inside run()
    from stoftsmc_drivers.cia402.od_client import SetupSession
    session = SetupSession.__new__(SetupSession)    # no buses: the receiver polls a master with nothing in
    session.master = types.SimpleNamespace(_fds=None, _poll=lambda *a, **k: None, _sdo_inbox=[])
    session.lock, session._stop, session.clients = threading.Lock(), threading.Event(), [None, None]
    all_started, read, first = threading.Barrier(2), threading.Event(), []
    def work(j, client):
        all_started.wait()
        if j == 0:
            time.sleep(0.3)
            first.append(threading.get_native_id())
            global snapshot
            snapshot = helpers_now()
            read.set()
        read.wait()
    session.run(work)
    own = types.SimpleNamespace(native_id=first[0])
    helper = types.SimpleNamespace(close=lambda: None)
elif sys.argv[1] == "port":
    from stoftsmc_daemon.port.server import Server, listen_socket
    listener, _ = listen_socket(os.path.join(tempfile.mkdtemp(), "p.sock"))
    helper = Server(listener, None, lambda *a: None).start()
    own = helper.thread
elif sys.argv[1] == "heartbeat":     # the drive master's thread, on the two events it waits on
    from stoftsmc_drivers.cia402.heartbeat_producer import HeartbeatProducer
    hb = types.SimpleNamespace(_hb_idle=threading.Event(), _hb_quit=threading.Event())
    own = threading.Thread(target=HeartbeatProducer._heartbeat_thread, args=(hb,), daemon=True)
    own.start()
    helper = types.SimpleNamespace(close=lambda: (hb._hb_quit.set(), hb._hb_idle.set(), own.join()))
else:
    import numpy as np
    from stoftsmc_daemon.log.schema import record_view_dtype, ring_dtype
    from stoftsmc_daemon.port.view import LoopView
    from stoftsmc_daemon.safety import Cause, State
    from stoftsmc_daemon.telemetry import Foxglove, FoxgloveSection
    class S:
        state, cause, reason = State.RUN, Cause.NONE, ""
    view = LoopView(np.zeros(1, record_view_dtype(ring_dtype(0))), S(), "pd", "g", lambda *a, **k: None)
    helper = Foxglove(FoxgloveSection(port=0, rate_hz=50), view, [f"j{i}" for i in range(6)]).start()
    own = helper._thread
time.sleep(0.3)
threads = snapshot if snapshot is not None else helpers_now()
print(json.dumps({"refused": refused, "before": before, "main": where(0), "own": threads.pop(own.native_id),
                  "others": list(threads.values()), "other": os.SCHED_OTHER, "fifo": os.SCHED_FIFO,
                  "reset_on_fork": os.SCHED_RESET_ON_FORK}))
helper.close()
"""


def helper_threads_under_a_realtime_main(which: str, helper_priority: int) -> dict:
    """[policy, priority, CPUs] of the helper's own thread (``own``) and of every other thread but the main
    one (``others``), in a fresh process whose main thread is the loop, pinned to the first of its CPUs.
    Skips only where the process may not take SCHED_FIFO (PermissionError: no CAP_SYS_NICE, no
    RLIMIT_RTPRIO); any warning of the loop's set-up beyond that fails. ``want_own``: where the helper
    should be, as configured; ``normal``: SCHED_OTHER off the loop's CPU."""
    out = subprocess.run([sys.executable, "-c", SCRIPT, which, str(helper_priority)],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    if r.get("not_permitted"):
        pytest.skip("RT scheduling not permitted here (SCHED_FIFO: PermissionError)")
    assert r["refused"] == [], r
    loop_cpu = r["before"][0]
    assert r["main"] == [r["fifo"], 50, [loop_cpu]]      # the loop's thread really is real-time and pinned
    r["helpers"] = [c for c in r["before"] if c != loop_cpu] or r["before"]    # the loop's CPU left to it
    r["normal"] = [r["other"], 0, r["helpers"]]
    r["want_own"] = ([r["fifo"] | r["reset_on_fork"], helper_priority, r["helpers"]] if helper_priority
                     else r["normal"])
    return r
