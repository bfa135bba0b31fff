"""A daemon's log in the tools robotics engineers use: rosbags, mcap-ros2-support, the shipped layouts.

One short daemon run against ``stoftsmc simdrive`` on the built-in bus (compact level, the
default, with the Foxglove view on every tick) gives the file every test here reads.
"""

from __future__ import annotations

import importlib
import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from stoftsmc_daemon.log.block import N_COLS
from stoftsmc_daemon.log.ros2 import urdf_joint_names
from tests.helpers.daemon_run import E2E_H, daemon_config, run_pair

REPO = Path(__file__).resolve().parents[1]
LAYOUTS = REPO / "layouts"
ROS_TOPICS = {"/stoftsmc/cycle", "/stoftsmc/block", "/stoftsmc/config", "/stoftsmc/events", "/rosout",
              "/joint_states", "/stoftsmc/commands"}


@pytest.fixture(scope="module")
def daemon_log(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("daemonlog")
    # PD + gravity and the fault matrix's thresholds (tests/test_fault_matrix.py): a loaded shared host
    # keeps feedback stale; this log is about the format, its run must end as asked (exit 0)
    config = daemon_config(tmp, **{"log.level": "compact", "log.view_hz": round(1 / E2E_H),
                                   "controller.law": "pd-gravity", "safety.feedback_missing_ticks": 150,
                                   "safety.overrun_ticks": 1_000_000})
    code, out, err, run = run_pair(tmp, config, run_options=("--duration", 0.5))
    assert len(run.files) == 1, out
    assert code == 0, err
    return Path(run.files[0]), run


def test_rosbags_decodes_every_message_of_a_daemon_log(daemon_log):
    highlevel = importlib.import_module("rosbags.highlevel")
    path, run = daemon_log
    counts: dict[str, int] = {}
    rosout, ticks = [], []
    with highlevel.AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == ROS_TOPICS
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/rosout":
                rosout.append((msg.level, msg.name, msg.msg))
            elif conn.topic == "/stoftsmc/cycle":
                ticks.append(msg.tick)
            elif conn.topic == "/joint_states" and counts[conn.topic] == 1:
                assert list(msg.name) == urdf_joint_names(run.meta.get("urdf_path") or run.config["urdf_path"]) and len(msg.position) == 6
    # every event of the reader's /stoftsmc/events is on /rosout, in order; the daemon logs its states
    assert [m for _, _, m in rosout] == [e["reason"] for e in run.events]
    assert ("stoftsmc.state" in {n for _, n, _ in rosout}) and counts["/stoftsmc/config"] == 1
    assert ticks == list(run.views["tick"]) and counts["/joint_states"] == len(ticks) > 10
    assert counts["/stoftsmc/block"] >= 1


def test_mcap_ros2_support_decodes_every_message_of_a_daemon_log(daemon_log):
    decoder = importlib.import_module("mcap_ros2.decoder")
    from mcap.reader import make_reader

    path, run = daemon_log
    blocks = 0
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        assert {ch.message_encoding for ch in reader.get_summary().channels.values()} == {"cdr"}
        seen = set()
        for _, channel, _, msg in reader.iter_decoded_messages():
            seen.add(channel.topic)
            if channel.topic == "/stoftsmc/block":
                blocks += msg.count
                assert len(msg.data) <= N_COLS * (1 + 8 * msg.count)
            elif channel.topic == "/stoftsmc/cycle":
                at = int(np.searchsorted(run.views["tick"], msg.tick))
                assert list(msg.tau) == list(run.views["tau"][at])
    # a run without a command port logs no command: that channel is registered but empty
    assert seen == ROS_TOPICS - {"/stoftsmc/commands"} and blocks == len(run.cycles["tick"])


# ---------------------------------------------------------------------- layouts

def _topic_fields(path: Path) -> dict[str, dict[str, int]]:
    """topic -> {field: array length (0 for a scalar)} of every message definition in the log."""
    from mcap.reader import make_reader

    out: dict[str, dict[str, int]] = {}
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    for ch in summary.channels.values():
        text = summary.schemas[ch.schema_id].data.decode().split("=" * 80)[0]
        fields = {}
        for line in text.splitlines():
            m = re.match(r"\s*([\w/]+?)(?:\[(\d*)\])?\s+(\w+)\s*(?:#.*)?$", line)
            if m:
                n = m.group(2)
                fields[m.group(3)] = 0 if n is None else int(n) if n else 10**9   # [] unbounded
        out[ch.topic] = fields
    return out


def _check(ref: str, topic: str, field: str, index: str | None, fields: dict[str, dict[str, int]]) -> str | None:
    if topic not in fields:
        return f"{ref}: no topic {topic} in the log"
    if field not in fields[topic]:
        return f"{ref}: {topic} has no field {field}"
    n = fields[topic][field]
    if index is not None and not int(index) < n:
        return f"{ref}: {topic}.{field} has {n} elements"
    if index is None and n:
        return f"{ref}: {topic}.{field} is an array, the layout names no element"
    return None


def foxglove_refs(layout: dict) -> list[str]:
    """Every message path of the layout: Plot series, Raw Messages paths, the Log panel's topic."""
    refs = []
    for key, cfg in layout["configById"].items():
        if key.startswith("Plot!"):
            refs += [p["value"] for p in cfg["paths"]]
        elif key.startswith("RawMessages!"):
            refs.append(cfg["topicPath"])
        elif key.startswith("RosOut!"):
            refs.append(cfg["topicToRender"] + ".msg")
    return refs


def plotjuggler_refs(root: ET.Element) -> list[str]:
    return [c.get("name") for c in root.iter("curve")]


def test_layouts_name_only_topics_and_fields_the_log_has(daemon_log):
    fields = _topic_fields(daemon_log[0])
    fox = json.loads((LAYOUTS / "foxglove.json").read_text())
    pj = ET.parse(LAYOUTS / "plotjuggler.xml").getroot()
    bad = []
    fox_refs, pj_refs = foxglove_refs(fox), plotjuggler_refs(pj)
    for ref in fox_refs:
        m = re.fullmatch(r"(/[\w/]+?)\.(\w+)(?:\[(\d+)\])?", ref)
        bad.append(f"{ref}: not a topic.field[i] path" if m is None else _check(ref, *m.groups(), fields))
    for ref in pj_refs:
        m = re.fullmatch(r"(/[\w/]+)/(\w+)(?:\[(\d+)\])?", ref)
        bad.append(f"{ref}: not a /topic/field[i] curve" if m is None else _check(ref, *m.groups(), fields))
    assert [b for b in bad if b] == []
    # what the issue asks of each layout: e1 per joint, tau and its limit, z3 and d_true, timing, events
    for refs, sep in ((fox_refs, "."), (pj_refs, "/")):
        want = {f"/stoftsmc/cycle{sep}{f}[{j}]" for f in ("e1", "tau", "tau_cmd", "z3", "d_true") for j in range(6)}
        want |= {f"/stoftsmc/cycle{sep}{f}" for f in ("latency_ns", "compute_ns", "wake_late_ns")}
        assert want <= set(refs)
        assert any(r.startswith("/rosout") for r in refs)
    # every panel the Foxglove tabs lay out is configured, and every configured panel is laid out
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    placed = [p for tab in fox["configById"][fox["layout"]]["tabs"] for p in leaves(tab["layout"])]
    assert sorted(placed) == sorted(k for k in fox["configById"] if not k.startswith("Tab!"))


def test_layout_check_catches_a_wrong_field(daemon_log):
    fields = _topic_fields(daemon_log[0])
    assert _check("x", "/stoftsmc/cycle", "e1", "6", fields) == "x: /stoftsmc/cycle.e1 has 6 elements"
    assert _check("x", "/stoftsmc/cycle", "e3", "0", fields) == "x: /stoftsmc/cycle has no field e3"
    assert _check("x", "/stoftsmc/cyc", "e1", "0", fields) == "x: no topic /stoftsmc/cyc in the log"
    assert _check("x", "/stoftsmc/cycle", "tau", None, fields).endswith("names no element")
    assert _check("x", "/rosout", "level", None, fields) is None
