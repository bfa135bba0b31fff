"""A daemon run's bus decoded by the independent decoder, checked against the standard and the run's log.

``stoftsmc simdrive`` + ``stoftsmc run --case I`` at h = 1 ms on the built-in bus, every frame of
both channels recorded by listen-only nodes in their own processes. What the wire must show:
NMT pre-operational then start for each drive and reset communication at the end; every SDO
request answered, none aborted, the set-up writing CST (0x6060 = 10), 0x6076, heartbeats and the
PDO mappings; RPDO1 = (0x6040, 0x6071), TPDO1 = (0x6064, 0x606C), TPDO2 = (0x6041), TPDO3 =
(0x60E4:01, the dual-encoder drive's motor encoder) as mapped over SDO, every TPDO3 the same angle
as its SYNC's TPDO1 at the motor encoder's own resolution (the ideal plant's joints do not bend);
the SYNC counter advancing by the periods the log's ticks say; each tick's RPDO1 torque equal
to the logged current, its controlword Table 28's "enable operation" while running; the enable
and disable paths through Table 28's commands and Table 30's states; each TPDO1's position the
logged q of the tick that read it; heartbeats "operational" from every node and the master.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from stoftsmc_daemon.log.schema import FLAG_STOP_RAMP
from tests.helpers.daemon_run import check_records, daemon_config, state_events

from . import cia_decoder as cia
from .wire_run import MASTER_ID, capture_run, stale

H = 0.001


@pytest.fixture(scope="module")
def wire(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wire")
    # PD + gravity and the fault matrix's thresholds: a loaded shared host keeps feedback stale
    # (tests/test_fault_matrix.py); this run is about the frames, so it must not fault
    config = daemon_config(tmp, h=H, **{"controller.law": "pd-gravity", "safety.feedback_missing_ticks": 150,
                                        "safety.overrun_ticks": 1_000_000,
                                        # the motor encoder on the wire too (demo.yaml leaves it unmapped)
                                        "bus.cia402.motor_position_pdo": True})
    code, _out, err, w = capture_run(tmp, config, run_options=("--duration", "0.6"))
    assert code == 0, err
    assert w.cap.lost == {"can0": 0, "can1": 0}, f"the sniffers lost frames: {w.cap.lost}"
    return w


@pytest.mark.slow
def test_nmt_and_heartbeats(wire):
    for d in wire.drives:
        frames = wire.cap.frames[d.channel]
        cmds = [cia.nmt(data)[0] for cob, data in frames if cob == 0x000 and cia.nmt(data)[1] in (0, d.node)]
        # the set-up in pre-operational, the loop in operational, reset communication to leave
        assert cmds[0] == "enter pre-operational" and "start" in cmds and cmds[-1] == "reset communication", cmds
        assert cmds.index("start") > cmds.index("enter pre-operational")
        states = {cia.heartbeat(data) for cob, data in frames if cob == 0x700 + d.node}
        assert "operational" in states, (d, states)
    for ch, frames in wire.cap.frames.items():
        master = [cia.heartbeat(data) for cob, data in frames if cob == 0x700 + MASTER_ID]
        assert master and set(master) == {"operational"}, (ch, set(master))


@pytest.mark.slow
def test_sdo_set_up_is_answered_and_maps_the_pdos(wire):
    for d in wire.drives:
        od, pairs = cia.replay_sdo(wire.cap.frames[d.channel], d.node)
        assert pairs, f"no SDO traffic to node {d.node}"
        assert all(a is not None for _q, a in pairs), [q for q, a in pairs if a is None]
        aborts = [(q, a) for q, a in pairs if a.command == "abort"]
        assert not aborts, [(hex(a.index), hex(a.abort), cia.ABORT_CODES.get(a.abort)) for _q, a in aborts]
        for q, a in pairs:      # each answer is the matching confirmation, for the same object
            expect = {"initiate download": "initiate download", "initiate upload": "initiate upload"}
            if q.command in expect:
                assert a.command == expect[q.command], (q, a)
        assert od.written[(0x6060, 0)] == bytes([10])                  # cyclic synchronous torque
        assert od.u(0x6076, 0) == round(d.rated_torque * 1000)         # mN·m
        assert od.pdo("RPDO1") == (0x200 + d.node, [0x6040, 0x6071])
        assert od.pdo("TPDO1") == (0x180 + d.node, [0x6064, 0x606C])
        assert od.pdo("TPDO2") == (0x280 + d.node, [0x6041])
        assert od.pdo("TPDO3") == (0x380 + d.node, [0x60E4]) and od.pdo_subs("TPDO3") == [(0x60E4, 1)]
        assert od.u(0x1802, 2) == 1                                    # every SYNC
        assert od.u(0x1016, 1) >> 16 == MASTER_ID                      # it watches the master's heartbeat


@pytest.mark.slow
def test_sync_counter_advances_by_the_logged_periods(wire):
    ticks = wire.run.cycles["tick"]
    for ch, s in wire.syncs.items():
        frames = wire.cap.frames[ch]
        counters = [cia.sync_counter(frames[i][1]) for i in s]
        assert all(c is not None and 1 <= c <= 240 for c in counters), ch
        loop = counters[wire.sync0:wire.sync0 + wire.run.n]
        steps = [(b - a) % 240 for a, b in itertools.pairwise(loop)]
        # one period per tick; a tick the loop skipped after an overrun advances the counter by the gap
        assert steps == [int(x) for x in np.diff(ticks)], ch


@pytest.mark.slow
def test_each_ticks_rpdo1_carries_the_logged_current_and_enable_operation(wire):
    run = wire.run
    check_records(run)
    c = run.cycles
    ramp = (c["flags"] & FLAG_STOP_RAMP) != 0
    stopping = next(e for e in state_events(run) if e["data"]["state"] == "STOPPING")["tick"]
    cw_seen = set()
    for i in range(run.n):
        for d in wire.drives:
            pdo = wire.rpdo1(d, i)
            cw, permille = pdo[0x6040], pdo[0x6071]
            # the logged current is the one the ‰ value means (the master rounds to whole ‰)
            assert wire.current_of(d, permille) == pytest.approx(c["current"][i, d.joint], rel=1e-12, abs=1e-12), \
                (i, d.joint, permille, c["current"][i, d.joint])
            name = cia.controlword(cw)
            cw_seen.add(name)
            if c["tick"][i] < stopping:
                assert cw == cia.ENABLE_OPERATION and name == "enable operation", (i, hex(cw))
            elif ramp[i]:
                assert name in ("switch on", "enable operation"), (i, hex(cw))   # brakes engaged: disable operation
    assert "switch on" in cw_seen     # the stop's brake phase: "disable operation" (0x0007)
    assert np.all(c["current"][-1] == 0.0)


@pytest.mark.slow
def test_enable_and_disable_walk_tables_28_and_30(wire):
    for d in wire.drives:
        frames = wire.cap.frames[d.channel]
        cws = [int.from_bytes(data[:2], "little") for cob, data in frames if cob == 0x200 + d.node]
        names = []
        for cw in cws:
            n = cia.controlword(cw)
            if not names or names[-1] != n:
                names.append(n)
        # power off while the pose is measured, the enable steps, the stop's "disable operation"
        # (brakes close under torque), then disable voltage
        assert names == ["disable voltage", "shutdown", "switch on", "enable operation", "switch on",
                         "disable voltage"], names
        states = []
        for cob, data in frames:
            if cob == 0x280 + d.node:
                s = cia.statusword(int.from_bytes(data, "little"))
                if not states or states[-1] != s:
                    states.append(s)
        enable = states.index("Operation enabled")
        assert states[enable - 3:enable + 1] == ["Switch on disabled", "Ready to switch on", "Switched on",
                                                  "Operation enabled"], states
        assert states[-1] == "Switch on disabled", states


@pytest.mark.slow
def test_each_tpdo1_position_is_the_logged_q(wire):
    """The positions logged in records with every drive's feedback in (not stale) are the drive's TPDO1
    positions decoded, in the drive's own order (a subsequence of them: a loaded host's simulated drive
    may answer a late SYNC late or not at all, and a listener reads two senders' frames in either order,
    so the frames are matched per drive, not by their place between SYNCs)."""
    run = wire.run
    q = run.cycles["q"]
    rows = np.nonzero(~stale(run))[0]
    assert len(rows) > run.n // 4, f"only {len(rows)} of {run.n} records had every drive's feedback"
    for d in wire.drives:
        od = wire.od(d)
        cob, _ = od.pdo("TPDO1")
        pos = [wire.position_rad(d, od.decode_pdo("TPDO1", data)[0x6064])
               for c, data in wire.cap.frames[d.channel] if c == cob]
        p = 0
        for i in rows:
            while p < len(pos) and pos[p] != q[i, d.joint]:
                p += 1
            assert p < len(pos), f"record {i}: joint {d.joint + 1}'s q {q[i, d.joint]!r} rad: no TPDO1 after the last"


@pytest.mark.slow
def test_each_tpdo3_is_its_tpdo1s_angle_at_the_motor_encoders_resolution(wire):
    """The k-th TPDO3 of a drive answers the same SYNC as its k-th TPDO1 (one sender's frames keep their
    order, both go out together); on the rigid ideal plant the motor angle is the link's, so the two
    decode to the same angle within half a motor count plus one link count."""
    for d in wire.drives:
        od = wire.od(d)
        frames = wire.cap.frames[d.channel]
        link = [wire.position_rad(d, od.decode_pdo("TPDO1", x)[0x6064]) for c, x in frames if c == 0x180 + d.node]
        motor = [wire.motor_position_rad(d, od.decode_pdo("TPDO3", x)[0x60E4])
                 for c, x in frames if c == 0x380 + d.node]
        assert len(motor) == len(link) > wire.run.n // 2, (d, len(motor), len(link))
        tol = math.pi / d.motor_counts_per_rev + 2 * math.pi / d.counts_per_rev + 1e-12
        worst = max(abs(a - b) for a, b in zip(link, motor))
        assert worst <= tol, (d, worst, tol)
        assert len(set(motor)) > 10                                   # the arm moved: not a constant
