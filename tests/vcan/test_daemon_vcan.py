"""The daemon and the simulated drive on a real SocketCAN bus (vcan0/vcan1), as two processes.

Same tests as tests/test_daemon_e2e.py, on ``interface: socketcan`` with the
``vcan_channels`` fixture. Tick: h = 20 ms (``VCAN_H``): in the QEMU guest Python
runs 10-20x slower than on the host and a SocketCAN echo round trip measured
2.4-3.4 ms median (VCAN-VM.md); 20 ms is a tick the guest holds with the lockstep
simulated drive. Gains: ur5.yaml's ``tuned`` with C1 capped at 0.5/h and L4 scaled
by 1 ms/h (offline sim of this variant: max |e1| 0.41 deg over Case I).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.test_daemon_e2e import (check_records, daemon_config, fault_record, run_pair, state_events)

pytestmark = pytest.mark.vcan

VCAN_H = 0.02
BOUND_DEG = 2.0


def test_daemon_tracks_case_i_on_vcan(tmp_path, vcan_channels):
    config = daemon_config(tmp_path, h=VCAN_H, interface="socketcan", channels=tuple(vcan_channels[:2]))
    code, out, err, run = run_pair(tmp_path, config, run_options=("--duration", 3))
    print(out, err)
    counts = check_records(run)
    if code != 0 and counts["skipped"] > 1:
        pytest.xfail(f"guest stall: {counts['skipped']} ticks skipped (lockstep plant), then {err.strip()}")
    assert code == 0, err
    assert [e["data"]["state"] for e in state_events(run)] == ["RUN", "STOPPING", "STOPPED"]
    stop = state_events(run)[1]["tick"]
    c = run.cycles
    maxe = np.degrees(np.abs(c["e1"][c["tick"] < stop])).max(axis=0)
    print(f"vcan, h = {VCAN_H * 1e3:g} ms: {counts}; max |e1| (deg) {np.round(maxe, 3)}")
    assert (maxe < BOUND_DEG).all()


def test_daemon_faults_on_emcy_on_vcan(tmp_path, vcan_channels):
    config = daemon_config(tmp_path, h=VCAN_H, interface="socketcan", channels=tuple(vcan_channels[:2]))
    code, out, err, run = run_pair(tmp_path, config, sim_options=("--inject-emcy", "can1:1@60"),
                                   run_options=("--duration", 10))
    assert code == 1, err
    assert "EMCY" in err.strip().splitlines()[-1]
    i, rec = fault_record(run)
    fault = state_events(run)[-1]
    print(f"vcan EMCY at SYNC 60: fault at tick {rec['tick']}, {fault['data']['sync'] - 61} SYNCs later")
    assert fault["data"]["cause"] == "EMCY" and fault["data"]["sync"] == 61
