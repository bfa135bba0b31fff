"""ROS-native logs: rosbags (pure Python) and mcap-ros2-support decode every message of a sim log."""

import importlib
from pathlib import Path

import numpy as np
import pytest

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.log import CycleLogger, read_log
from stoftsmc_daemon.log.block import N_COLS
from stoftsmc_daemon.log.ros2 import urdf_joint_names
from stoftsmc_daemon.log.schema import block_ros2msg_definition, ros2msg_definition
from tests.helpers.configs import UR5

MSG_DIR = Path(__file__).resolve().parents[1] / "stoftsmc_msgs" / "msg"


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("ros2") / "sim.mcap"
    assert main(["sim", "--config", str(UR5), "--case", "III", "--duration", "0.3", "--out", str(path)]) == 0
    return path


def test_shipped_msg_files_are_the_field_table():
    assert (MSG_DIR / "Cycle.msg").read_text() == ros2msg_definition()
    assert (MSG_DIR / "CycleBlock.msg").read_text() == block_ros2msg_definition()


def test_rosbags_decodes_every_message(sim_log):
    highlevel = importlib.import_module("rosbags.highlevel")
    counts = {}
    with highlevel.AnyReader([sim_log]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == {"/stoftsmc/cycle", "/stoftsmc/block", "/stoftsmc/config", "/stoftsmc/events",
                              "/rosout", "/joint_states", "/stoftsmc/commands"}
        assert conns["/stoftsmc/config"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/joint_states" and counts[conn.topic] == 1:
                assert list(msg.name) == urdf_joint_names(read_log(sim_log).meta.get("urdf_path") or
                                                          read_log(sim_log).config["urdf_path"])
                assert len(msg.position) == 6
            if conn.topic == "/stoftsmc/cycle" and counts[conn.topic] == 1:
                assert msg.tick == 0 and len(msg.z3) == 6
            if conn.topic == "/rosout":
                assert msg.name.startswith("stoftsmc.") and msg.level in (10, 20, 30, 40, 50)
    run = read_log(sim_log)
    assert counts["/stoftsmc/config"] == 1 and counts["/stoftsmc/cycle"] == len(run.views["tick"]) == 3
    assert counts["/joint_states"] == 3 and "/rosout" not in counts  # a sim without events


def test_events_reach_rosout_as_rcl_interfaces_log(tmp_path):
    highlevel = importlib.import_module("rosbags.highlevel")
    with CycleLogger(tmp_path / "ev.mcap", {}, drop_when_full=False) as lg:
        for k, level in enumerate(("info", "warning", "fault")):
            lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
            lg.commit()
            lg.event(level, "state", f"reason {k}")
    with highlevel.AnyReader([Path(lg.close()[0])]) as reader:
        logs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/rosout"]
    assert [(m.level, m.name, m.msg, m.function) for m in logs] == [
        (20, "stoftsmc.state", "reason 0", "tick 0"), (30, "stoftsmc.state", "reason 1", "tick 1"),
        (50, "stoftsmc.state", "reason 2", "tick 2")]
    origin = read_log(tmp_path / "ev.mcap").meta["log_time_origin_ns"]
    assert logs[1].stamp.sec * 10**9 + logs[1].stamp.nanosec == origin + 1_000_000  # t = 1 ms


def test_mcap_ros2_support_decodes_every_message(sim_log):
    decoder = importlib.import_module("mcap_ros2.decoder")
    from mcap.reader import make_reader

    run = read_log(sim_log)
    with open(sim_log, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        meta = list(reader.iter_metadata())
        n = 0
        for _, channel, _message, msg in reader.iter_decoded_messages():
            n += 1
            if channel.topic == "/stoftsmc/block":
                assert len(msg.data) == N_COLS * (1 + 8 * msg.count) and msg.first_tick >= 0
            if channel.topic == "/stoftsmc/cycle":
                at = int(np.searchsorted(run.cycles["tick"], msg.tick))
                assert list(msg.tau) == list(run.cycles["tau"][at])
    assert n > 5 and meta and meta[0].name == "stoftsmc" and '"run_id"' in meta[0].metadata["run_config"]


def test_logs_from_before_the_ros2_profile_still_read(tmp_path):
    """Profile "", config and events as plain JSON channels, cycles CDR: what earlier versions wrote."""
    import json

    from mcap.writer import Writer

    from stoftsmc_daemon.log import codec
    from stoftsmc_daemon.log.schema import CDR_HEADER, record_dtype

    rows = np.zeros(3, record_dtype(1))          # schema version 1: the record before q_true
    rows["tick"], rows["q"] = np.arange(3), 0.25
    path = tmp_path / "old.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="stoftsmc 0.1")
        cyc = w.register_channel("/stoftsmc/cycle", "cdr", w.register_schema("stoftsmc_msgs/msg/Cycle", "ros2msg",
                                                                             ros2msg_definition().encode()))
        cfg = w.register_channel("/stoftsmc/config", "json", w.register_schema("stoftsmc.Config", "jsonschema", b"{}"))
        ev = w.register_channel("/stoftsmc/events", "json", w.register_schema("stoftsmc.Event", "jsonschema", b"{}"))
        w.add_message(cfg, log_time=0, publish_time=0, data=json.dumps(
            {"schema_version": 1, "run_id": "ab", "file_index": 1, "config": {"law": "pd-gravity"}}).encode())
        for r in rows:
            w.add_message(cyc, log_time=0, publish_time=0, data=CDR_HEADER + r.tobytes())
        w.add_message(ev, log_time=0, publish_time=0, data=codec.json_dumps(
            {"tick": 2, "t": "NaN", "level": "info", "kind": "state", "reason": "old"}))
        w.finish()
    run = read_log(path)
    assert run.level == "full" and run.config == {"law": "pd-gravity"} and list(run.cycles["tick"]) == [0, 1, 2]
    assert run.events[0]["reason"] == "old" and np.isnan(run.events[0]["t"])
    assert np.all(run.cycles["q"] == 0.25) and np.isnan(run.cycles["q_true"]).all()   # a field it lacks: NaN
