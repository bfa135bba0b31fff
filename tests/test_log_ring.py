"""The hand-off ring: a full ring drops (never blocks), counts, and the writer logs the gap as an event."""

import numpy as np

from stoftsmc_daemon.log import CycleLogger, read_log


def test_full_ring_drops_and_logs_gap_events(tmp_path):
    n = 20000
    with CycleLogger(tmp_path / "drop.mcap", {}, ring_slots=16) as lg:
        for k in range(n):  # far faster than the writer encodes: the 16-slot ring overflows
            lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
            lg.commit()
        dropped = lg.dropped
    run = read_log(lg.close())
    gaps = [e for e in run.events if e["kind"] == "log_gap"]
    assert dropped > 0 and gaps
    assert sum(e["data"]["lost"] for e in gaps) == dropped
    assert run.n + dropped == n
    present = set(run.cycles["tick"].tolist())
    for e in gaps:
        lost = range(e["data"]["from_tick"], e["data"]["to_tick"] + 1)
        assert len(lost) == e["data"]["lost"] and not present.intersection(lost)
        assert e["level"] == "warning" and "ring full" in e["reason"]
    assert present | {k for e in gaps for k in range(e["data"]["from_tick"], e["data"]["to_tick"] + 1)} == set(range(n))


def test_wait_mode_for_offline_sims_loses_nothing(tmp_path):
    with CycleLogger(tmp_path / "wait.mcap", {}, ring_slots=16, drop_when_full=False) as lg:
        for k in range(5000):
            lg.record["tick"][0] = k
            lg.commit()
    run = read_log(lg.close())
    assert lg.dropped == 0 and (run.cycles["tick"] == np.arange(5000)).all()
    assert not [e for e in run.events if e["kind"] == "log_gap"]


def test_events_carry_tick_and_time(tmp_path):
    with CycleLogger(tmp_path / "ev.mcap", {}, drop_when_full=False) as lg:
        for k in range(10):
            lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
            lg.commit()
        lg.event("fault", "drive", "joint 3 EMCY 0x2310")
        lg.event("info", "state", "ramp down", tick=20)
    ev = read_log(lg.close()).events
    assert ev[0] == {"tick": 9, "t": 9 * 1e-3, "level": "fault", "kind": "drive", "reason": "joint 3 EMCY 0x2310"}
    assert ev[1]["tick"] == 20 and abs(ev[1]["t"] - 0.020) < 1e-12
