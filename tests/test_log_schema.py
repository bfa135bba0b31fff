"""Schema table, bitwise round trip of every cycle field through a real file, JSON NaN policy, third-party decode."""

import importlib
import json
import re

import numpy as np
import pytest
from mcap.reader import make_reader

from stoftsmc_daemon.log import CycleLogger, codec, read_log, schema

# float64 values that a careless encoding loses: signs of zero, subnormals, extremes, non-finite, NaN payloads
SPECIAL = np.array([
    0.0, -0.0, 5e-324, -5e-324, 2.2250738585072009e-308, 2.2250738585072014e-308, 1.7976931348623157e308,
    -1.7976931348623157e308, np.inf, -np.inf, 0.1, 1 / 3, -123456789.123456789, 1e-300, 2.0 ** 52 + 1, np.pi,
])
NAN_BITS = [0x7FF8000000000000, 0xFFF8000000000000, 0x7FF8000000000123, 0x7FF0000000000001]
SPECIAL = np.concatenate([SPECIAL, np.array(NAN_BITS, np.uint64).view(np.float64)])
INTS = np.array([0, 1, -1, 2 ** 63 - 1, -2 ** 63, 0x7FF, schema.FLAG_FAULT | schema.FLAG_OVERRUN | 0b101], np.int64)


def _rows(n):
    rows = np.zeros(n, schema.RECORD_DTYPE)
    rng = np.random.default_rng(1)
    for f in schema.CYCLE_FIELDS:
        if f.kind == "joint":
            rows[f.name] = rng.choice(SPECIAL, size=(n, schema.N_JOINTS))
        elif f.kind == "float":
            rows[f.name] = rng.choice(SPECIAL, size=n)
        elif f.name != "tick":
            rows[f.name] = rng.choice(INTS, size=n)
    rows["tick"] = np.arange(n) * 3 + 2 ** 40  # strictly increasing, large
    return rows


def test_dtype_ros2msg_and_table_derive_from_one_field_list():
    assert schema.RECORD_DTYPE.names == schema.FIELD_NAMES
    assert schema.FIELD_NAMES[:4] == ("tick", "t", "q", "v") and "d_true" in schema.FIELD_NAMES
    assert schema.RECORD_DTYPE.itemsize == 8 * sum(6 if f.kind == "joint" else 1 for f in schema.CYCLE_FIELDS)
    assert schema.RECORD_DTYPE["q"].shape == (6,) and schema.RECORD_DTYPE["flags"] == np.dtype("<i8")
    defs = [ln.split("#")[0].split() for ln in schema.ros2msg_definition().splitlines() if ln.split("#")[0].strip()]
    assert [d[1] for d in defs] == list(schema.FIELD_NAMES)
    table = schema.markdown_table()
    assert all(f"| `{n}` |" in table for n in schema.FIELD_NAMES)
    assert set(schema.cycle_json_schema()["required"]) == set(schema.FIELD_NAMES)
    assert (schema.FLAG_SATURATED_SHIFT, schema.FLAG_FAULT, schema.FLAG_STALE_FEEDBACK, schema.FLAG_OVERRUN) == \
        (0, 256, 512, 1024)


def test_every_field_round_trips_bitwise_through_a_file(tmp_path):
    rows = _rows(500)
    with CycleLogger(tmp_path / "rt.mcap", {"seed": 1}, drop_when_full=False) as lg:
        for r in rows:
            lg.record[0] = r
            lg.commit()
    run = read_log(lg.close())
    assert run.n == len(rows)
    for name in schema.FIELD_NAMES:
        got, want = run.cycles[name], rows[name]
        assert got.shape == want.shape, name
        assert (got.view(np.uint64) == want.view(np.uint64)).all(), f"{name} not bitwise equal"


def test_json_channels_are_strict_json_and_nonfinite_round_trips():
    def strict(const):
        raise AssertionError(f"non-standard JSON constant {const}")

    ev = {"tick": 3, "t": float("nan"), "level": "info", "kind": "k", "reason": "r",
          "data": {"x": [float("inf"), -float("inf"), -0.0, 5e-324]}}
    raw = codec.json_dumps(ev)
    json.loads(raw, parse_constant=strict)
    back = codec.json_loads(raw)
    assert np.isnan(back["t"]) and back["data"]["x"] == ["Infinity", "-Infinity", -0.0, 5e-324]
    assert str(np.copysign(1, back["data"]["x"][2])) == "-1.0"
    with pytest.raises(TypeError, match="cannot store"):
        codec.json_dumps({"f": object()})


def _generic_cdr_decode(definition: str, payload: bytes) -> dict:
    """A decoder written only from the embedded ros2msg text (what a third-party tool has)."""
    sizes = {"int64": "<q", "float64": "<d"}
    out, p = {}, 4
    for line in definition.splitlines():
        line = line.split("#")[0].strip()
        if not line:
            continue
        typ, name = line.split()
        m = re.fullmatch(r"(\w+)\[(\d+)\]", typ)
        base, count = (m.group(1), int(m.group(2))) if m else (typ, 1)
        vals = np.frombuffer(payload, sizes[base], count, p)
        p += 8 * count
        out[name] = vals if m else vals[0]
    assert p == len(payload)
    return out


def test_third_party_reader_sees_schema_and_decodes_without_project_code(tmp_path):
    rows = _rows(50)
    with CycleLogger(tmp_path / "tp.mcap", {"seed": 2}, drop_when_full=False, view_hz=0) as lg:
        for r in rows:
            lg.record[0] = r
            lg.commit()
    path = lg.close()[0]
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 50 + 1
        topics = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
        assert topics["/stoftsmc/cycle"][0] == "cdr" and topics["/stoftsmc/cycle"][1].encoding == "ros2msg"
        assert reader.get_header().profile == "ros2"
        assert all(enc == "cdr" and sch.encoding == "ros2msg" for enc, sch in topics.values())
        assert topics["/stoftsmc/config"][1].name == "std_msgs/msg/String"
        definition = topics["/stoftsmc/cycle"][1].data.decode()
        msgs = [m for _, c, m in reader.iter_messages(topics=["/stoftsmc/cycle"], log_time_order=False)]
    dec = _generic_cdr_decode(definition, msgs[7].data)
    assert dec["tick"] == rows["tick"][7]
    assert (dec["tau"].view(np.uint64) == rows["tau"][7].view(np.uint64)).all()


def test_mcap_ros2_decoder_if_installed(tmp_path):
    decoder = importlib.import_module("mcap_ros2.decoder")
    with CycleLogger(tmp_path / "r2.mcap", {}, drop_when_full=False) as lg:
        lg.record["tick"][0], lg.record["q"][0] = 7, np.arange(6.0)
        lg.commit()
    with open(lg.close()[0], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[decoder.DecoderFactory()])
        (_, _, _, msg), = reader.iter_decoded_messages(topics=["/stoftsmc/cycle"])
    assert msg.tick == 7 and list(msg.q) == list(range(6))


def test_the_msg_files_and_the_docs_field_table_are_generated_from_the_schema(tmp_path, monkeypatch, capsys):
    from stoftsmc_daemon.log import schema_files
    assert schema_files.main(["--check"]) == 0
    # A hand edit of the docs' table is drift: --check names the file and exits 1; a rewrite mends it.
    doc = tmp_path / "log-format.md"
    doc.write_text(schema_files.DOC.read_text().replace("| `tick` | int64 |", "| `tick` | int32 |"))
    monkeypatch.setattr(schema_files, "DOC", doc)
    monkeypatch.setattr(schema_files, "ROOT", tmp_path)
    monkeypatch.setattr(schema_files, "generated", lambda: {doc: schema_files._with_table(doc.read_text())})
    assert schema_files.main(["--check"]) == 1
    assert "log-format.md: differs from log/schema.py" in capsys.readouterr().err
    assert schema_files.main([]) == 0 and schema_files.main(["--check"]) == 0
    assert "| `tick` | int64 |" in doc.read_text()
