"""A drive protocol registered from outside the package (as a plug-in would) is a first-class
protocol: the config loader accepts ``bus.protocol: toy`` and its ``bus.toy`` section,
``DriveMaster`` builds its master, the bus-load model counts its frames, and the daemon runs
on it end to end."""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np
import pytest

from stoftsmc_base.config_schema import Number, Section
from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import parse_config
from stoftsmc_daemon.daemon import Daemon
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.plant import Plant
from stoftsmc_drivers.bus_config import BusConfig
from stoftsmc_drivers.busload import bus_budget, frame_bits
from stoftsmc_drivers.framespec import FrameSpec
from stoftsmc_drivers.master import DriveMaster
from stoftsmc_drivers.master_base import DriveMasterBase
from stoftsmc_drivers.protocols import PROTOCOLS, register_protocol, unregister_protocol
from tests.fake_master import PlantMaster
from tests.helpers.drive_rig import config_dict

TOY_ID = 0x7A0


class ToyOptions(Section):
    frames: Number(1, 8, integer=True) = 1     # frames of 4 bytes each drive sends per tick


class ToyMaster(DriveMasterBase):
    """Just enough of a master for the table: the RT methods are never called here."""

    @classmethod
    def tick_frames(cls, bus_cfg: BusConfig, channel: str) -> list[FrameSpec]:
        drives = [d for d in bus_cfg.drives if d.channel == channel]
        return [FrameSpec(TOY_ID + d.node_id, 4) for d in drives for _ in range(bus_cfg.toy.frames)]

    def _on_frame(self, bus, msg): ...
    def _tick_complete(self): return True
    def configure(self): ...
    def enable(self, timeout=2.0, *, reset_faults=False, hold=None): ...
    def sync(self, periods=1): ...
    def collect(self, deadline_ns): return self.feedback
    def write(self, tau): return np.zeros(self.n)
    def zero_and_quick_stop(self): ...
    def disable(self, timeout=2.0): ...


@pytest.fixture
def toy():
    register_protocol("toy", __name__, "ToyMaster", f"{__name__}:ToyOptions")
    yield
    unregister_protocol("toy")


def _toy_config(**section):
    d = config_dict("virtual", ("a", "b"), protocol="toy", toy=section)
    return parse_config(d)


def test_a_registered_protocol_is_configured_built_and_counted(toy):
    cfg = _toy_config(frames=2)
    assert cfg.bus.protocol == "toy"
    assert cfg.bus.toy.frames == 2
    master = DriveMaster(cfg.bus, cfg.h)
    assert type(master) is ToyMaster and master.n == 6
    ch = bus_budget(cfg.bus, cfg.h)["channels"]["can0"]
    n0 = sum(d.channel == "can0" for d in cfg.bus.drives)
    assert len(ch["frames_per_tick"]) == 2 * n0
    assert ch["bits_per_tick"] == 2 * n0 * frame_bits(4)


def test_the_toy_section_is_validated_by_its_own_schema(toy):
    with pytest.raises(ConfigError, match=r"bus\.toy\.frames"):
        _toy_config(frames=9)


def test_a_name_already_taken_is_refused():
    with pytest.raises(ValueError, match="'cia402' is already registered"):
        register_protocol("cia402", __name__, "ToyMaster", f"{__name__}:ToyOptions")
    assert PROTOCOLS["cia402"].cls == "Cia402Master"


def test_after_unregister_the_name_is_unknown_again(toy):
    unregister_protocol("toy")
    with pytest.raises(ConfigError, match=r"bus\.protocol: expected one of"):
        _toy_config()


class ToyArmMaster(PlantMaster):
    """The toy protocol with an arm behind it: ur5.yaml's simulated plant in process (its "bus"),
    timed like the simulated drive (tests/fake_master.py). Built by ``DriveMaster`` from the table."""

    tick_frames = ToyMaster.tick_frames

    def __init__(self, bus_cfg: BusConfig, h: float):
        cfg = _toy_config()
        q0 = np.array(cfg.robot.initial_position, dtype=float)
        super().__init__(bus_cfg, h, Plant.from_config(cfg, "I"), q0)


@pytest.fixture
def toy_arm():
    register_protocol("toy", __name__, "ToyArmMaster", f"{__name__}:ToyOptions")
    yield
    unregister_protocol("toy")


def test_a_registered_protocol_runs_the_daemon_end_to_end(toy_arm, tmp_path):
    """docs/adding-a-protocol.md's last step: the daemon builds the toy protocol's master from the table
    (no master_factory), tracks Case I through it, stops in order, and its log replays bit for bit."""
    cfg = _toy_config()
    cfg = dataclasses.replace(cfg, controller=cfg.controller.model_copy(update={"law": "pd-gravity"}))
    d = Daemon(cfg, case="I", duration=0.3, log_dir=tmp_path, rt_priority=0, lock_memory=False)
    report = d.run()
    assert type(d.master) is ToyArmMaster
    assert report.exit_code == 0 and report.state == "STOPPED", report
    run = read_log(report.files)
    assert run.n >= 0.3 / cfg.h and np.all(run.cycles["tau"][-1] == 0.0)
    # the arm followed Case I's start through the toy protocol: PD + gravity on ur5.yaml's plant (20 %
    # mass error, elastic joints) left at most 1.758 deg here (J2, in process: the same every run)
    assert np.degrees(np.abs(run.cycles["e1"])).max() < 2.5
    assert main(["replay", *map(str, report.files), "--check"]) == 0


class RecordingToyMaster(ToyMaster):
    """A protocol written against the contract before ``_on_data``: it decodes ``_on_frame`` only."""

    def open(self):
        super().open()
        self.seen = []

    def _on_frame(self, bus, msg):
        self.seen.append((bus.channel, msg.arbitration_id, msg.is_extended_id, bytes(msg.data)))


def test_a_protocol_with_only_on_frame_gets_every_frame_the_built_in_bus_hands_over_raw():
    """The built-in bus gives the master a data frame as (COB-ID, payload); the base hook rebuilds the
    can.Message for a protocol that does not decode ``_on_data`` itself."""
    import can

    register_protocol("toyrec", __name__, "RecordingToyMaster", f"{__name__}:ToyOptions")
    try:
        tag = f"toyrec{os.getpid()}"
        cfg = parse_config(config_dict("localcan", (f"{tag}-0", f"{tag}-1"), protocol="toyrec", toyrec={}))
        master = DriveMaster(cfg.bus, cfg.h)
        master.open()
        peer = can.Bus(interface="localcan", channel=f"{tag}-1")
        try:
            peer.send_batch([can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False),
                             can.Message(arbitration_id=0x1ABCDE, data=b"\x03", is_extended_id=True)])
            t_end = time.monotonic() + 30.0
            while len(master.seen) < 2 and time.monotonic() < t_end:
                master._poll(time.monotonic_ns() + 100_000_000, until_done=False)
                time.sleep(0.01)
        finally:
            peer.shutdown()
            master.close()
        assert master.seen == [(f"{tag}-1", 0x181, False, b"\x01\x02"), (f"{tag}-1", 0x1ABCDE, True, b"\x03")]
    finally:
        unregister_protocol("toyrec")
