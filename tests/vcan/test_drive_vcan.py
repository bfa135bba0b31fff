"""The drive master and simulated drives on a real SocketCAN vcan pair, checked from a sniffer socket.

Lockstep with long deadlines (``vcan_timeout``): in the QEMU guest Python is
10-20x slower, so these check protocol and behaviour, never 1 ms timing.
"""

from __future__ import annotations

import socket
import time
from collections import Counter

import can
import numpy as np
import pytest

from stoftsmc_drivers.busload import bus_budget
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402 import sdo
from stoftsmc_drivers.cia402.sdo_setup import dual_encoder, setup_writes, vendor_writes
from stoftsmc_drivers.cia402.sync_counter import sync_writes
from stoftsmc_drivers.master import DriveMaster
from stoftsmc_drivers.master_base import EventKind
from tests.helpers.drive_rig import ProcessSim, make_config, write_config

pytestmark = pytest.mark.vcan
FAULT_TICK = 40


def _drain(bus: can.BusABC, into: list, quiet: float = 0.2) -> list:
    while (msg := bus.recv(quiet)) is not None:
        into.append(msg)
    return into


def _sniffer(channel: str) -> can.BusABC:
    """A socketcan bus that keeps every frame of a set-up: its receive queue is read only after
    configure() (hundreds of SDO frames and their answers), and the default queue dropped the last
    ones in the QEMU guest (the NMT start and the statusword after it went missing)."""
    bus = can.Bus(interface="socketcan", channel=channel)
    sock = bus.socket                                   # type: ignore[attr-defined]
    try:                                                # root (the guest): past net.core.rmem_max
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUFFORCE, 8 << 20)
    except (AttributeError, PermissionError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    return bus


def test_drive_protocol_on_vcan(vcan_channels, vcan_timeout, tmp_path):
    kw = dict(heartbeat_producer_ms=1000, heartbeat_consumer_ms=60000, sdo_timeout=min(vcan_timeout, 5.0))
    cfg = make_config("socketcan", vcan_channels, **kw)
    sniff = {name: _sniffer(ch) for name, ch in zip(("can0", "can1"), vcan_channels)}
    sim = ProcessSim(write_config(tmp_path / "vcan.yaml", "socketcan", vcan_channels, **kw),
                     "--inject-emcy", f"can1:2@{FAULT_TICK}", timeout=vcan_timeout * 4)
    m = DriveMaster(cfg.bus, cfg.h)
    seen = {"can0": [], "can1": []}
    try:
        m.open()
        m.configure()
        time.sleep(0.2)
        for name, b in sniff.items():
            _drain(b, seen[name])
        # -- set-up as seen on the bus: NMT pre-op, 0x1000 read, exactly the vendor, PDO/mode and SYNC
        #    writes configure() plans, NMT start
        for d in cfg.bus.drives:
            frames = [x for x in seen[d.channel] if x.arbitration_id in (c.NMT_ID, c.SDO_RX_BASE + d.node_id)
                      and (x.arbitration_id != c.NMT_ID or x.data[1] in (0, d.node_id))]
            assert bytes(frames[0].data) == bytes([0x80, d.node_id])
            assert bytes(frames[1].data) == sdo.upload_request(0x1000, 0)
            writes = [sdo.parse(bytes(x.data)) for x in frames[2:-1]]
            expect = (vendor_writes(d, cfg.bus) + setup_writes(d, cfg.bus)
                      + sync_writes(cfg.h, cfg.bus.options.sync_window_ms))
            assert [(w[1], w[2]) for w in writes] == [(e.index, e.sub) for e in expect]
            assert [sdo.expedited_payload(w[0], w[3]) for w in writes] == [e.data for e in expect]
            assert bytes(frames[-1].data) == bytes([0x01, d.node_id])
            answers = [x for x in seen[d.channel] if x.arbitration_id == c.SDO_TX_BASE + d.node_id]
            assert all(a.data[0] != sdo.CS_ABORT for a in answers) and len(answers) == len(expect) + 1
            # NMT start: the event-driven statusword TPDO2 once (Switch On Disabled), before any SYNC
            sws = [x for x in seen[d.channel] if x.arbitration_id == c.TPDO2_BASE + d.node_id]
            assert len(sws) == 1 and c.state_of(c.TPDO2.unpack(bytes(sws[0].data))[0]) == c.State.SWITCH_ON_DISABLED
            assert seen[d.channel].index(sws[0]) > seen[d.channel].index(frames[-1])
        # -- enable: controlword sequence on RPDO1 of node 1
        for b in sniff.values():
            _drain(b, [])
        m.enable(timeout=vcan_timeout * 2)
        enable_frames = _drain(sniff["can0"], [])
        cws = [c.RPDO1.unpack(bytes(x.data))[0] for x in enable_frames if x.arbitration_id == 0x201]
        steps = [cw for i, cw in enumerate(cws) if i == 0 or cw != cws[i - 1]]
        assert steps[:3] == [c.Cw.SHUTDOWN, c.Cw.SWITCH_ON, c.Cw.ENABLE_OPERATION]
        # -- ticks of PDO exchange up to and past the injected fault
        ticks = []
        faults = []
        for b in sniff.values():
            _drain(b, [], quiet=0.05)
        # read the sniffers every tick: a CAN_RAW socket left unread drops frames when its buffer fills
        counted = {name: [] for name in sniff}
        while m.feedback.tick < FAULT_TICK + 5:
            m.sync()
            fb = m.collect(time.monotonic_ns() + int(vcan_timeout * 1e9))
            assert not fb.missing.any(), fb.tick
            faults += [(fb.events[i].joint, fb.events[i].code, str(fb.events[i])) for i in range(len(fb.events))
                       if fb.events[i].kind == EventKind.FAULT]
            m.write(np.zeros(6))
            ticks.append(fb.tick)
            for name, b in sniff.items():
                while (x := b.recv(0)) is not None:
                    counted[name].append(x)
        assert [(j, code) for j, code, _ in faults] == [(4, 0x2310)] and "node 2 on can1" in faults[0][2]
        assert c.state_of(int(m.statusword[4])) == c.State.FAULT and m.feedback.fault[4]
        # -- bus-load model against the frames counted between SYNCs (heartbeats and EMCY excluded);
        # the event-driven statusword frames are counted apart and must be the model's event frames
        time.sleep(0.2)
        budget = bus_budget(cfg.bus, cfg.h)["channels"]
        events = {}
        for name, b in sniff.items():
            frames = _drain(b, counted[name])
            event_ids = {(f["id"], f["dlc"]) for f in budget[name]["event_frames"]}
            per_tick, cur, ev = [], None, []
            for x in frames:
                if x.arbitration_id == c.SYNC_ID:
                    cur = Counter({(0x80, x.dlc): 1})      # 1 byte: the SYNC counter
                    per_tick.append(cur)
                elif (x.arbitration_id, x.dlc) in event_ids:
                    ev.append((x.arbitration_id, c.TPDO2.unpack(bytes(x.data))[0]))
                elif cur is not None and x.arbitration_id < c.HEARTBEAT_BASE and not 0x81 <= x.arbitration_id <= 0xFF:
                    cur[(x.arbitration_id, x.dlc)] += 1
            model = Counter((f["id"], f["dlc"]) for f in budget[name]["frames_per_tick"])
            # SYNC, then per drive (3 a channel) RPDO1, TPDO1 and, with the motor encoder (0x60E4), TPDO3
            assert sum(model.values()) == 1 + 3 * (3 if dual_encoder(cfg.bus) else 2)
            assert len(per_tick) >= len(ticks) - 1
            assert all(t == model for t in per_tick[:-1]), (name, per_tick[:3], model)
            events[name] = ev
        # steady Operation Enabled sends no statusword; the fault sends Fault Reaction Active, then Fault
        assert events["can0"] == [], events
        assert [(i, c.state_of(sw)) for i, sw in events["can1"]] == [
            (0x282, c.State.FAULT_REACTION_ACTIVE), (0x282, c.State.FAULT)], events
    finally:
        m.close()
        for b in sniff.values():
            b.shutdown()
        code, out, err = sim.stop(timeout=vcan_timeout * 2)
    assert code == 0, (out, err)
