"""read_log's one-line LogFormatError for every kind of bad input."""

import json

import pytest
from mcap.writer import Writer

from stoftsmc_base.errors import LogFormatError
from stoftsmc_daemon.log import CycleLogger, read_log


def _mcap(path, config: dict | None):
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        topic = "/stoftsmc/config" if config is not None else "/other"
        ch = w.register_channel(topic, "json", sid)
        w.add_message(ch, log_time=0, publish_time=0, data=json.dumps(config or {"a": 1}).encode())
        w.finish()
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    with CycleLogger(tmp_path_factory.mktemp("g") / "good.mcap", {"k": 1}, drop_when_full=False) as lg:
        for k in range(2000):
            lg.record["tick"][0] = k
            lg.commit()
    return lg.close()[0]


def _msg(path) -> str:
    with pytest.raises(LogFormatError) as err:
        read_log([str(path)])
    text = str(err.value)
    assert "\n" not in text and str(path) in text
    return text


def test_not_mcap(tmp_path):
    p = tmp_path / "a.mcap"
    p.write_bytes(b"PK\x03\x04 zip file")
    assert "not an MCAP file" in _msg(p)


def test_empty(tmp_path):
    p = tmp_path / "e.mcap"
    p.write_bytes(b"")
    assert "empty file" in _msg(p)


def test_no_config_channel(tmp_path):
    assert "no /stoftsmc/config" in _msg(_mcap(tmp_path / "n.mcap", None))


def test_other_schema_version(tmp_path):
    cfg = {"schema_version": 99, "run_id": "x", "file_index": 1, "config": {}}
    assert "schema version 99" in _msg(_mcap(tmp_path / "v.mcap", cfg))


def test_no_cycles(tmp_path):
    cfg = {"schema_version": 1, "run_id": "x", "file_index": 1, "config": {}}
    assert "no /stoftsmc/cycle messages" in _msg(_mcap(tmp_path / "c.mcap", cfg))


def test_truncated_suggests_recover_and_can_be_read_anyway(good, tmp_path):
    data = open(good, "rb").read()
    p = tmp_path / "t.mcap"
    p.write_bytes(data[:-100])  # footer and part of the summary gone: all cycles still readable
    text = _msg(p)
    assert "truncated" in text and "stoftsmc log-recover" in text
    run = read_log([str(p)], allow_truncated=True)
    assert run.n == 2000 and run.truncated == [str(p)]


def test_missing_file(tmp_path):
    assert "cannot read" in _msg(tmp_path / "nope.mcap")
