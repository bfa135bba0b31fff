"""The simulated drive's cyclic path (compiled kernels) sends the same bits as its per-drive path.

Two SimDrives on recording buses, the demo's config and realistic plant: one as shipped, one
with the cyclic path switched off (every SYNC through ``SimNode``'s Python methods, the
reference). The same master frames go to both: set-up, enabling, a varied torque ramp, a
counter gap, a controlword that leaves Operation Enabled, a re-enable; every frame sent
and every object of every drive must be equal, and the cyclic path must have run.
"""

from __future__ import annotations

from collections import deque

import can
import numpy as np
import pytest

from stoftsmc_daemon.config import load_config, packaged_config, parse_config
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402 import sdo
from stoftsmc_drivers.cia402.sdo_setup import setup_writes
from stoftsmc_drivers.cia402.sync_counter import advance, sync_writes
from stoftsmc_drivers.sim.cyclic import CyclicPath
from stoftsmc_drivers.sim.drive import SimDrive


def _config(statusword: str = "on_change", motor_position_pdo: bool = False):
    """demo.yaml with no statusword inhibit time: the event TPDOs then do not depend on the wall clock.
    ``motor_position_pdo``: the dual-encoder drives' 0x60E4:01 in TPDO3 (demo.yaml leaves it unmapped)."""
    raw = dict(load_config(packaged_config("demo.yaml")).raw)
    raw["bus"] = {**raw["bus"], "cia402": {**raw["bus"]["cia402"], "statusword": statusword,
                                            "statusword_inhibit_ms": 0, "motor_position_pdo": motor_position_pdo}}
    return parse_config(raw, "demo.yaml, no inhibit", base_dir=None)


CFG = _config()


class RecBus:
    def __init__(self):
        self.sent: list[tuple[int, bytes, bool]] = []

    def send(self, m):
        self.sent.append((m.arbitration_id, bytes(m.data), m.is_error_frame))

    def shutdown(self):
        pass


class Off(CyclicPath):
    """The cyclic path never taken: the reference."""

    def steady(self, now, releasing=False):
        return False


def _msg(cob, data):
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


class Pair:
    def __init__(self, monkeypatch, cfg=CFG):
        self.sims, self.buses = [], []
        for cyclic in (True, False):
            plant = Plant.from_config(cfg, "I")
            plant.reset(np.array(cfg.robot.initial_position, dtype=float))
            sim = SimDrive(cfg.bus, cfg.h, plant, lossy=cfg.sim.lossy, seed=cfg.seed)
            if not cyclic:
                sim._cyclic = Off(sim.nodes, [ch.name for ch in cfg.bus.channels])
            buses = {ch.name: RecBus() for ch in cfg.bus.channels}
            sim.open(buses)
            self.sims.append(sim)
            self.buses.append(buses)
        self.cfg = cfg
        self.counter = 0
        for d in cfg.bus.drives:
            for w in setup_writes(d, cfg.bus) + sync_writes(cfg.h, 5.0):
                self.feed({d.channel: [_msg(c.SDO_RX_BASE + d.node_id, sdo.download_request(w.index, w.sub, w.data))]})
        for ch in self.buses[0]:
            self.feed({ch: [_msg(c.NMT_ID, bytes([c.NmtCommand.START, 0]))]})

    def feed(self, frames):
        for sim, buses in zip(self.sims, self.buses):
            queues = {name: deque() for name in buses}
            for ch, ms in frames.items():
                queues[ch].extend(ms)
            sim._process(queues)

    def tick(self, permille, cw=c.Cw.ENABLE_OPERATION, periods=1, skip=()):
        frames = {ch.name: [] for ch in self.cfg.bus.channels}
        for j, d in enumerate(self.cfg.bus.drives):
            if j not in skip:                             # the master's RPDO lost: the drive holds its setpoint
                frames[d.channel].append(_msg(c.RPDO1_BASE + d.node_id, c.RPDO1.pack(int(cw), permille[j])))
        self.counter = advance(self.counter, periods)
        for ch in frames:
            frames[ch].append(_msg(c.SYNC_ID, bytes([self.counter])))
        self.feed(frames)

    def enable_and_hold(self, ticks):
        """Enable every drive, then ``ticks`` steady SYNCs at 200 ‰ (the brakes open on the way)."""
        for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
            self.tick([0] * 6, cw=cw)
        for _ in range(ticks):
            self.tick([200] * 6)

    def assert_same(self):
        a, b = self.buses
        for ch in a:
            assert a[ch].sent == b[ch].sent, ch
        sa, sb = self.sims
        for na, nb in zip(sa.nodes, sb.nodes):
            # the dictionaries first: reading one settles the cyclic path's last SYNC (its _prev_cw too)
            assert {k: o.value for k, o in na.od.items()} == {k: o.value for k, o in nb.od.items()}
            assert na.state == nb.state and na._prev_cw == nb._prev_cw
        assert np.array_equal(sa.plant.q, sb.plant.q) and np.array_equal(sa.plant.v, sb.plant.v)
        assert np.array_equal(sa.held, sb.held)


@pytest.mark.parametrize("motor_position_pdo", [False, True])
def test_cyclic_path_sends_the_per_drive_paths_bits(monkeypatch, motor_position_pdo):
    calls = []
    real_apply = CyclicPath.apply

    def counting(self):
        releasing = any(n.brake.closed for n in self.nodes)
        ok = real_apply(self)
        calls.append(ok)
        if ok and releasing:
            during_release.append(1)
        return ok

    during_release = []

    monkeypatch.setattr(CyclicPath, "apply", counting)
    p = Pair(monkeypatch, _config(motor_position_pdo=motor_position_pdo))
    for _ in range(30):                                   # before enable: power off, brakes closed
        p.tick([200] * 6, cw=c.Cw.DISABLE_VOLTAGE)
    assert calls == [True] * 29                           # the start-up check's rounds: the cyclic path (the
                                                          # first SYNC sets the brakes' hold, per drive)
    p.assert_same()
    for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
        p.tick([0] * 6, cw=cw)
    rng = np.random.default_rng(3)
    for k in range(300):                                  # brakes open after release_s, then the cyclic path
        p.tick(rng.integers(-400, 400, 6).tolist(), skip=(2,) if k % 37 == 5 else ())
    before = len(calls)
    p.tick([30000, -30000, 0, 5000, -5000, 1], periods=3)     # a counter gap; torques at the limits
    assert calls[before:] == [True]                        # inside the SYNC window: the cyclic path too
    for _ in range(20):
        p.tick([100] * 6)
    p.tick([0] * 6, cw=c.Cw.SWITCH_ON)              # leaves Operation Enabled (brakes close first)
    for _ in range(60):
        p.tick([0] * 6, cw=c.Cw.SWITCH_ON)
    for _ in range(100):
        p.tick([50] * 6)                                   # enabled again
    p.assert_same()
    assert sum(calls) > 250                                # the cyclic path did most SYNCs
    assert False in calls                                  # and handed the disabling controlword back
    assert len(during_release) > 40                        # the brakes' release too (58 SYNCs, the joints held)


@pytest.mark.parametrize("statusword", ["every_sync", "on_change"])
def test_tpdo1_once_per_sync_per_drive(monkeypatch, statusword):
    p = Pair(monkeypatch, _config(statusword))
    for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
        p.tick([0] * 6, cw=cw)
    for _ in range(200):
        p.tick([10] * 6)
    for b in p.buses[0].values():
        b.sent.clear()
    for b in p.buses[1].values():
        b.sent.clear()
    for _ in range(10):
        p.tick([10] * 6)
    p.assert_same()
    tpdo1 = [cob for b in p.buses[0].values() for cob, _, _ in b.sent if c.TPDO1_BASE < cob <= c.TPDO1_BASE + 127]
    assert len(tpdo1) == 60


def test_dual_encoder_tpdo3_carries_the_motor_encoder_at_its_own_resolution(monkeypatch):
    """feedback dual with 0x60E4:01 mapped: every SYNC each drive's TPDO3 (0x380 + node, 4 B) is the motor
    encoder's whole counts (827392 per joint turn), TPDO1's position the link encoder's (2^19): on the
    elastic plant they differ by the spring's deflection."""
    p = Pair(monkeypatch, _config(motor_position_pdo=True))
    for cw in (c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION, c.Cw.ENABLE_OPERATION):
        p.tick([0] * 6, cw=cw)
    for _ in range(200):
        p.tick([60] * 3 + [10] * 3)         # ‰ of rated: a load on every spring
    for buses in p.buses:
        for b in buses.values():
            b.sent.clear()
    p.tick([60] * 3 + [10] * 3)
    p.assert_same()
    plant = p.sims[0].plant
    dq = []
    for j, d in enumerate(p.cfg.bus.drives):
        sent = p.buses[0][d.channel].sent
        (pos, _vel), = [c.TPDO1.unpack(x) for cob, x, _ in sent if cob == c.TPDO1_BASE + d.node_id]
        motor, = [x for cob, x, _ in sent if cob == c.TPDO3_BASE + d.node_id]
        assert len(motor) == 4
        counts = int.from_bytes(motor, "little", signed=True)
        assert counts == round(plant.motor_measured[j] / (2 * np.pi / 827392))
        dq.append(counts * 2 * np.pi / 827392 - pos * 2 * np.pi / 2**19)
    # the spring's deflection now (the plant has run one period ahead, its deflection moves far slower)
    deflection = plant.motor_position - plant.q
    assert np.allclose(dq, deflection, atol=1e-4), (dq, deflection)
    assert np.abs(deflection).max() > 20 * 2 * np.pi / 827392          # the springs do bend (J2: 45 counts)


def test_sdo_after_a_steady_sync_reads_what_its_tpdo1_sent(monkeypatch):
    """The cyclic path writes a SYNC's objects when one is first read: an SDO upload queued behind
    the SYNC must still read the position and velocity that SYNC's TPDO1 carried."""
    p = Pair(monkeypatch)
    p.enable_and_hold(250)
    for buses in p.buses:
        for b in buses.values():
            b.sent.clear()
    frames = {ch.name: [] for ch in p.cfg.bus.channels}
    for d in p.cfg.bus.drives:
        frames[d.channel].append(_msg(c.RPDO1_BASE + d.node_id, c.RPDO1.pack(int(c.Cw.ENABLE_OPERATION), -300)))
    p.counter = advance(p.counter, 1)
    for ms in frames.values():
        ms.append(_msg(c.SYNC_ID, bytes([p.counter])))
    for d in p.cfg.bus.drives:                            # queued behind the SYNC
        for index in (c.OD_POSITION_ACTUAL, c.OD_VELOCITY_ACTUAL, c.OD_TARGET_TORQUE):
            frames[d.channel].append(_msg(c.SDO_RX_BASE + d.node_id, sdo.upload_request(index, 0)))
    p.feed(frames)
    p.assert_same()
    for d in p.cfg.bus.drives:                            # node ids repeat across the two channels
        sent = p.buses[0][d.channel].sent
        pos, vel = c.TPDO1.unpack(next(data for cob, data, _ in sent if cob == c.TPDO1_BASE + d.node_id))
        ups = [data for cob, data, _ in sent if cob == c.SDO_TX_BASE + d.node_id]
        got = [int.from_bytes(u[4:8], "little", signed=True) for u in ups]
        assert got[0] == pos and got[1] == vel
        assert got[2] & 0xFFFF == (-300) & 0xFFFF              # the target torque latched at that SYNC


def test_an_object_written_between_steady_syncs_is_not_overwritten_by_the_last_one(monkeypatch):
    """The cyclic path writes a SYNC's objects only when one is first read or written (HotObj):
    a target torque downloaded by SDO between two steady SYNCs, then a SYNC without that drive's
    RPDO1, applies the downloaded target on both paths, not the last SYNC's."""
    p = Pair(monkeypatch)
    p.enable_and_hold(250)
    d = p.cfg.bus.drives[2]
    p.feed({d.channel: [_msg(c.SDO_RX_BASE + d.node_id,
                             sdo.download_request(c.OD_TARGET_TORQUE, 0, (-70).to_bytes(2, "little", signed=True)))]})
    p.tick([200] * 6, skip=(2,))
    p.assert_same()
    for sim in p.sims:
        od = sim.nodes[2].od
        assert od[(c.OD_TARGET_TORQUE, 0)].value == -70
        assert od[(c.OD_TORQUE_ACTUAL, 0)].value == -70              # inside 0x6072 and the current limit
        assert sim.nodes[1].od[(c.OD_TORQUE_ACTUAL, 0)].value == 200  # the others' RPDO1


def test_a_controlword_the_drive_writes_itself_between_steady_syncs_is_kept(monkeypatch):
    """A write that no frame brings (the heartbeat consumer's 0x6007 reaction: the disable voltage
    command executed in 0x6040, on the wall clock) settles the last steady SYNC before it: the next
    SYNC, without that drive's RPDO1, evaluates the written controlword on both paths."""
    p = Pair(monkeypatch)
    p.enable_and_hold(250)
    for sim in p.sims:
        n = sim.nodes[2]
        n.od[(c.OD_ABORT_CONNECTION, 0)].value = 2                # disable voltage
        assert not n.abort_connection(0x8130)
    for _ in range(100):                                  # the brake closes, then the power goes off
        p.tick([200] * 6, skip=(2,))
    p.assert_same()
    for sim in p.sims:
        assert sim.nodes[2].od[(c.OD_CONTROLWORD, 0)].value == c.Cw.DISABLE_VOLTAGE
        assert sim.nodes[2].state == c.State.SWITCH_ON_DISABLED
        assert sim.nodes[1].state == c.State.OPERATION_ENABLED


_NO_COMPILE_IN_THE_LOOP = r"""
import json, sys
sys.path.insert(0, sys.argv[1])
import simdrive_sync as S
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.sim import cyclic_kernels as K

sim, _buses = S._rig(sys.argv[2])                   # SimDrive() ran the kernels' warm-up
kernels = {n: f for n, f in vars(K).items() if hasattr(f, "signatures")}
before = {n: len(f.signatures) for n, f in kernels.items()}
counter = 0
for cw in [c.Cw.DISABLE_VOLTAGE] * 30 + [c.Cw.SHUTDOWN, c.Cw.SWITCH_ON] + [c.Cw.ENABLE_OPERATION] * 400:
    queues, counter = S._cycle(sim, counter, int(cw), [7] * 6)
    sim._process(queues)
print(json.dumps({"before": before, "after": {n: len(f.signatures) for n, f in kernels.items()},
                  "enabled": all(n.state == c.State.OPERATION_ENABLED for n in sim.nodes)}))
"""


def test_the_warm_up_compiles_every_kernel_signature_the_syncs_use():
    """A kernel first called with another array type (read-only, another dtype) compiles inside the
    loop, at the first steady SYNC: seconds in the QEMU guest, where the drives then went silent past
    the master's heartbeat-consumer time. A fresh process: the warm-up's signatures are all it has."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", _NO_COMPILE_IN_THE_LOOP, str(root / "bench"),
                          str(root / "config" / "demo.yaml")], capture_output=True, text=True, timeout=300,
                         check=True, cwd=root)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["enabled"]
    assert r["after"] == r["before"], "compiled after the warm-up: " + ", ".join(
        n for n in r["after"] if r["after"][n] != r["before"][n])
