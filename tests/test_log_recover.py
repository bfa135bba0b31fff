"""stoftsmc log-recover: a truncated log becomes a complete indexed file; bad input exits 2."""

import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from stoftsmc_daemon import cli
from stoftsmc_daemon.log import CycleLogger, read_log


def _log(path, n):
    with CycleLogger(path, {"case": "recover"}, drop_when_full=False, flush_s=0.01) as lg:
        for k in range(n):
            lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
            lg.record["tau"][0] = np.cos(k * 1e-3 + np.arange(6))
            lg.commit()
            if k % 200 == 0:  # let several chunks close so a cut leaves whole chunks behind
                import time
                time.sleep(0.02)
    return lg.close()[0]


@pytest.fixture(scope="module")
def truncated(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    full = _log(str(d / "full.mcap"), 3000)
    data = open(full, "rb").read()
    cut = d / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    return cut


def test_recover_writes_complete_indexed_file(truncated, tmp_path, capsys):
    out = tmp_path / "fixed.mcap"
    assert cli.main(["log-recover", str(truncated), str(out)]) == 0
    said = capsys.readouterr().out
    assert "recovered" in said and "input damaged" in said
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.chunk_indexes
    n_cycles = summary.statistics.channel_message_counts[
        next(c.id for c in summary.channels.values() if c.topic == "/stoftsmc/cycle")]
    assert f"/stoftsmc/cycle: {n_cycles}" in said
    run = read_log([out])  # strict read succeeds
    assert 0 < run.n == n_cycles < 3000
    assert (run.cycles["tick"] == np.arange(run.n)).all()


def test_recover_refuses_to_overwrite(truncated, tmp_path, capsys):
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"keep")
    assert cli.main(["log-recover", str(truncated), str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert out.read_bytes() == b"keep"


@pytest.mark.parametrize("content, message", [(b"hello world, not mcap", "not an MCAP file"),
                                              (b"", "empty file"), (None, "no such file")])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, content, message):
    src = tmp_path / "in.mcap"
    if content is not None:
        src.write_bytes(content)
    assert cli.main(["log-recover", str(src), str(tmp_path / "out.mcap")]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out.mcap").exists()


def test_exit_code_through_a_real_process(tmp_path):
    src = tmp_path / "junk.mcap"
    src.write_bytes(b"\x00" * 64)
    proc = subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", "log-recover", str(src),
                           str(tmp_path / "o.mcap")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not an MCAP file" in proc.stderr and "Traceback" not in proc.stderr
