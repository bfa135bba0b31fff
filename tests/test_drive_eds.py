"""Drives from their device descriptions: the simulated drive's EDS, canopen's SDO server and client,
segmented transfers, the ``bus.cia402`` ``eds:`` / ``sdo:`` keys and what they put on the bus."""

from __future__ import annotations

import configparser
import dataclasses
import queue
import threading
import time

import can
import canopen
import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import load_config
from stoftsmc_drivers.cia402 import eds
from stoftsmc_drivers.cia402 import frames as c
from stoftsmc_drivers.cia402.drive_master import Cia402Master
from stoftsmc_drivers.cia402.sdo_setup import setup_writes, vendor_writes
from stoftsmc_drivers.cia402.sync_counter import sync_writes
from stoftsmc_drivers.sim.node import SimNode
from tests.helpers.daemon_run import Sim, daemon_config

EDS = eds.EDS_DIR / eds.SIMDRIVE_EDS
LABEL = "wrist 1, joint 3 (segmented)"


@pytest.fixture(scope="module")
def cfg(tmp_path_factory):
    return load_config(daemon_config(tmp_path_factory.mktemp("eds")))


def test_eds_is_cia306_and_lists_exactly_its_objects():
    ini = configparser.RawConfigParser()
    ini.optionxform = str
    ini.read(EDS)
    assert ini["FileInfo"]["EDSVersion"] == "4.0" and ini["DeviceInfo"]["NrOfRXPDO"] == "4"
    listed = {}
    for section in ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects"):
        n = int(ini[section]["SupportedObjects"])
        listed[section] = [int(ini[section][str(k)], 16) for k in range(1, n + 1)]
    assert listed["MandatoryObjects"] == [0x1000, 0x1001, 0x1018]
    assert all(0x2000 <= i < 0x6000 for i in listed["ManufacturerObjects"])
    objects = {int(s, 16) for s in ini.sections() if len(s) == 4 and all(ch in "0123456789ABCDEF" for ch in s)}
    assert sorted(objects) == sorted(sum(listed.values(), []))
    for s in ini.sections():                         # every record's SubNumber matches its sub-sections
        if s in {f"{i:04X}" for i in objects} and ini[s]["ObjectType"] in ("0x8", "0x9"):
            subs = [x for x in ini.sections() if x.startswith(s + "sub")]
            assert int(ini[s]["SubNumber"]) == len(subs), s


def test_the_set_up_writes_only_objects_of_the_eds_and_they_are_writable(cfg):
    od = canopen.import_od(str(EDS), node_id=3)
    for d in cfg.bus.drives:
        for w in setup_writes(d, cfg.bus):
            var = od.get_variable(w.index, w.sub)
            assert var is not None and var.writable and len(var) == 8 * len(w.data), str(w)
    assert od[0x1400][1].default == 0x203 and od[0x1A00][1].default == 0x60410010   # $NODEID resolved


def test_simnode_dictionary_is_the_eds(cfg):
    d = cfg.bus.drives[4]
    n = SimNode(d)
    od = canopen.import_od(str(EDS), node_id=d.node_id)
    numeric = {k for k, v in eds.variables(od) if v.data_type in canopen.objectdictionary.NUMBER_TYPES}
    assert set(n.od) == numeric
    assert n.od[(c.OD_RATED_TORQUE, 0)].value == round(d.rated_torque * 1000)          # the config's motor
    assert n.od[(0x6007, 0)].hi == 3 and not n.od[(c.OD_STATUSWORD, 0)].writable
    assert n.od[(c.OD_MODES_OF_OPERATION, 0)].allowed == (0, c.MODE_CST)


class _Direct:
    """A canopen SDO client wired straight to one SimNode (its frames in, the answers out)."""

    def __init__(self, node: SimNode):
        from canopen.sdo import SdoClient

        self.node = node
        self.client = SdoClient(0x600 + node.node_id, 0x580 + node.node_id, canopen.ObjectDictionary())
        self.client.network = self
        self.client.responses = queue.Queue()
        self.frames: list[bytes] = []

    def send_message(self, can_id, data, remote=False):
        self.frames.append(bytes(data))
        for cob, resp in self.node.on_sdo(bytes(data)):
            assert cob == 0x580 + self.node.node_id
            self.client.on_response(cob, resp, 0.0)


def test_segmented_upload_and_download_against_the_simulated_drive(cfg):
    link = _Direct(SimNode(cfg.bus.drives[0]))
    assert link.client.upload(0x1008, 0).decode() == "stoftsmc simulated CiA 402 drive"
    assert link.frames[0][0] == 0x40 and link.frames[1][0] == 0x60        # initiate, then segments
    link.frames.clear()
    link.client.download(0x2101, 0, LABEL.encode())
    assert link.frames[0][0] == 0x21 and int.from_bytes(link.frames[0][4:8], "little") == len(LABEL)
    assert len(link.frames) == 1 + -(-len(LABEL) // 7)                    # 7 data bytes per segment
    assert link.client.upload(0x2101, 0).decode() == LABEL
    # a segmented write of the wrong length to a numeric object is refused at its end (CiA 301)
    with pytest.raises(canopen.SdoAbortedError) as exc:
        link.client.download(0x6060, 0, b"\x0a\x00", force_segment=True)
    assert exc.value.code == 0x06070010
    link.client.download(0x6060, 0, b"\x0a", force_segment=True)
    assert link.node.od[(0x6060, 0)].value == 10
    # NMT reset node forgets the written string
    link.node.on_nmt(c.NmtCommand.RESET_NODE)
    assert link.client.upload(0x2101, 0).decode() == "axis"


def _with_cia402(cfg, **keys):
    opts = cfg.bus.options.model_validate({**cfg.bus.options.model_dump(), **keys})
    bus = cfg.bus.model_copy(update={"cia402": opts})
    bus.__dict__.pop("options", None)               # the cached_property of the copied model
    return dataclasses.replace(cfg, bus=bus) if dataclasses.is_dataclass(cfg) else cfg.model_copy(update={"bus": bus})


def test_vendor_writes_are_typed_by_the_eds_and_refusals_name_the_key(cfg, tmp_path):
    c2 = _with_cia402(cfg, sdo=[{"index": 0x2100, "sub": 0, "value": 800}],
                      drives={3: {"sdo": [{"index": 0x2101, "sub_index": 0, "value": LABEL}]}})
    w0 = vendor_writes(c2.bus.drives[0], c2.bus)
    assert [(w.index, w.sub, w.data) for w in w0] == [(0x2100, 0, (800).to_bytes(2, "little"))]
    w3 = vendor_writes(c2.bus.drives[3], c2.bus)
    assert [(w.index, w.data) for w in w3] == [(0x2100, b"\x20\x03"), (0x2101, LABEL.encode())]
    bad = [({"index": 0x2100, "value": 99999}, "bus.cia402.sdo[0]: 0x2100:00 (Current loop bandwidth) expects "
                                               "100..5000, got 99999 (joint 0, stoftsmc-simdrive.eds)"),
           ({"index": 0x6041, "value": 1}, "bus.cia402.sdo[0]: 0x6041:00 (Statusword) is read-only"),
           ({"index": 0x2222, "value": 1}, "bus.cia402.sdo[0]: 0x2222:00 is not in the drive's EDS/DCF"),
           ({"index": 0x2100, "value": "fast"}, "bus.cia402.sdo[0]: 0x2100:00 (Current loop bandwidth) expects a "
                                                "number, got 'fast'")]
    for entry, message in bad:
        with pytest.raises(ConfigError) as exc:
            vendor_writes(cfg.bus.drives[0], _with_cia402(cfg, sdo=[entry]).bus)
        assert str(exc.value).startswith(message)
    # a DCF: its ParameterValue entries are written, for the joint that names it only
    dcf = tmp_path / "joint2.dcf"
    dcf.write_text(EDS.read_text().replace("[2100]\nParameterName=Current loop bandwidth\n",
                                           "[2100]\nParameterName=Current loop bandwidth\nParameterValue=1500\n"))
    c3 = _with_cia402(cfg, drives={2: {"eds": str(dcf)}})
    assert [(w.index, w.data, w.why) for w in vendor_writes(c3.bus.drives[2], c3.bus)] == [
        (0x2100, (1500).to_bytes(2, "little"), "joint2.dcf ParameterValue")]
    assert vendor_writes(c3.bus.drives[1], c3.bus) == []


def test_master_writes_the_vendor_sdos_over_the_bus_and_ends_its_threads(tmp_path):
    config = daemon_config(tmp_path, **{"bus.cia402.sdo": [{"index": 0x2100, "sub": 0, "value": 800}],
                                        "bus.cia402.drives": {3: {"sdo": [{"index": 0x2101, "sub": 0, "value": LABEL}]}}})
    cfg = load_config(config)
    sniff = {ch.name: can.Bus(interface=cfg.bus.interface, channel=ch.channel) for ch in cfg.bus.channels}
    sim = Sim(config)
    threads_before = {t.name for t in threading.enumerate()}
    m = Cia402Master(cfg.bus, cfg.h)
    try:
        m.open()
        m.configure()
        # canopen's set-up threads ended; the master's own heartbeat thread runs until close()
        assert {t.name for t in threading.enumerate()} == threads_before | {"stoftsmc-heartbeat"}
        seen = {name: [] for name in sniff}
        for name, b in sniff.items():          # heartbeats never stop: read what is queued, 0.3 s at most
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end and (msg := b.recv(0.05)) is not None:
                seen[name].append(msg)
    finally:
        m._goodbye()
        m.close() if hasattr(m, "close") else None
        sim.stop()
        for b in sniff.values():
            b.shutdown()
    assert {t.name for t in threading.enumerate()} == threads_before
    for d in cfg.bus.drives:
        req = [bytes(x.data) for x in seen[d.channel] if x.arbitration_id == 0x600 + d.node_id]
        resp = [bytes(x.data) for x in seen[d.channel] if x.arbitration_id == 0x580 + d.node_id]
        assert req[0] == bytes.fromhex("4000100000000000")                     # 0x1000 first
        assert req[1] == bytes.fromhex("2b002100") + (800).to_bytes(2, "little") + b"\0\0"
        assert all(r[0] != 0x80 for r in resp) and len(resp) == len(req)
        n_setup = len(setup_writes(d, cfg.bus)) + len(sync_writes(cfg.h, cfg.bus.options.sync_window_ms))
        if d.joint == 3:
            assert req[2][0] == 0x21 and req[2][1:4] == bytes.fromhex("012100")   # segmented initiate, 0x2101
            segs = req[3:3 + -(-len(LABEL) // 7)]
            assert b"".join(s[1:8] for s in segs)[:len(LABEL)] == LABEL.encode()
            assert len(req) == 1 + 1 + 1 + len(segs) + n_setup
        else:
            assert len(req) == 1 + 1 + n_setup
