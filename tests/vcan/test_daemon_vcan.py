"""The daemon and the simulated drive on a real SocketCAN bus (vcan0/vcan1), as two processes.

Same tests as tests/test_daemon_e2e.py, on ``interface: socketcan`` with the
``vcan_channels`` fixture. Tick: h = 100 ms (``VCAN_H``). In the QEMU guest (TCG, 2 vCPUs) at
h = 20 ms every tick overran (wake-up to setpoints sent 24.5 ms median); at 50 ms the quiet guest
held with margin (20.3 ms median, 27.5 ms p99; the feedback deadline is 0.6 h = 30 ms), but with one
host core busy the guest ran 2.3-2.5x slower (47.0-50.4 ms median, 77.9-79.1 ms p99): at 50 ms
nearly every tick overran, and runs ended on FEEDBACK_MISSING (the EMCY test before its EMCY). At
100 ms the loaded guest's tick fits (deadline 60 ms). The law is PD + gravity (``SLOW_GUEST_HOLD``):
the equivalent-control laws' hold diverged into the speed limit when feedback came a tick late. The
guest runs Case II's hold phase only (the first 1.5 s, before the payload at t = 2 s). At 100 ms this
is a protocol and behaviour test, not a performance one.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.daemon_run import (
    SLOW_GUEST_HOLD,
    check_records,
    daemon_config,
    drive_tick,
    fault_record,
    run_pair,
    stall_fault,
    state_events,
)

pytestmark = pytest.mark.vcan

VCAN_H = 0.1
# The slow guest often delivers feedback a tick or more late; the equivalent-control laws' hold
# diverged into the speed limit before the injected EMCY here (λ = 0: z² − z + 1 = 0 on the unit
# circle; λ = 0.5 still did under load): these protocol tests hold with SLOW_GUEST_HOLD.
# The drives' heartbeat consumer at 10 s in the guest: before the master heartbeat from its own
# thread outside the cyclic loop, the guest's slow start-up paused it past 2 s (EMCY 0x8130 before
# the first tick); in the loop only sync() heartbeats, and the guest's stalls of a tick under load
# are long. These tests are about the protocol on SocketCAN, not the consumer time.
GUEST_LAW = {**SLOW_GUEST_HOLD, "bus.heartbeat_consumer_ms": 10000}
# deg, max |e1| over the hold, joint 3 the largest: 0.496-0.516 in three runs on the host's localcan at this h
# and law (0.050 at 50 ms: sampled at 10 Hz the PD holds less stiffly), 0.492 in the quiet guest; 3x the largest.
BOUND_DEG = 1.55
# The EMCY test's drive tick: the start-up's rounds before the loop were 13 SYNCs at 100 ms on the host and 11
# in the loaded guest, so the EMCY comes at loop tick 12-14, 5-7 ticks before the run's end (1.9 s).
EMCY_AT = 25


def test_daemon_holds_case_ii_on_vcan(tmp_path, vcan_channels):
    config = daemon_config(tmp_path, h=VCAN_H, interface="socketcan", channels=tuple(vcan_channels[:2]), **GUEST_LAW)
    code, out, err, run = run_pair(tmp_path, config, sim_options=("--case", "II"),
                                   run_options=("--duration", 1.5, "--case", "II"))
    print(out, err)
    counts = check_records(run)
    if (why := stall_fault(run, code, err)) is not None:
        pytest.xfail(f"guest {why}")   # the lockstep simulated drive's known limit (STALL_CAUSES)
    assert code == 0, err
    assert [e["data"]["state"] for e in state_events(run)] == ["RUN", "STOPPING", "STOPPED"]
    stop = state_events(run)[1]["tick"]
    c = run.cycles
    maxe = np.degrees(np.abs(c["e1"][c["tick"] < stop])).max(axis=0)
    print(f"vcan, h = {VCAN_H * 1e3:g} ms: {counts}; max |e1| (deg) {np.round(maxe, 3)}")
    assert (maxe < BOUND_DEG).all()


def test_daemon_faults_on_emcy_on_vcan(tmp_path, vcan_channels):
    config = daemon_config(tmp_path, h=VCAN_H, interface="socketcan", channels=tuple(vcan_channels[:2]), **GUEST_LAW)
    code, _out, err, run = run_pair(tmp_path, config,
                                   sim_options=("--inject-emcy", f"can1:1@{EMCY_AT}", "--case", "II"),
                                   run_options=("--duration", 1.9, "--case", "II"))
    assert code == 1, err
    assert "EMCY" in err.strip().splitlines()[-1]
    i, rec = fault_record(run)
    fault = state_events(run)[-1]
    at = drive_tick(run, i, fault)
    plant_ticks = at - int(rec["tick"]) + run.cycles["tick"]          # each record's SYNC, in drive ticks
    due = int(plant_ticks[plant_ticks >= EMCY_AT][0])   # the drive's first SYNC at or after EMCY_AT
    print(f"vcan EMCY at drive tick {EMCY_AT}: fault at tick {rec['tick']}, drive tick {at} (due {due})")
    assert fault["data"]["cause"] == "DRIVE_FAULT" and at == due
