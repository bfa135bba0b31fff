"""replay: metrics from a log, and --check re-running the controller bit for bit."""

import json

import numpy as np
import pytest

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.commands.replay import _controller
from stoftsmc_daemon.log import CycleLogger, read_log
from stoftsmc_daemon.log.derive import complete
from tests.helpers.configs import UR5


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    path = d / "sim.mcap"
    js = d / "sim.json"
    assert main(["sim", "--config", str(UR5), "--case", "III", "--duration", "0.6",
                 "--out", str(path), "--json", str(js)]) == 0
    return path, json.loads(js.read_text())


def rewrite(src, dst, edit):
    """Copy a log record by record through the logger, letting ``edit(k, rec)`` change one."""
    log = read_log([str(src)])
    complete(log, _controller(log.config))  # a compact log's derived fields, so the copy is a full log
    with CycleLogger(str(dst), log.config) as logger:
        rec = logger.record
        for k in range(log.n):
            for name in rec.dtype.names:
                rec[name][0] = log.cycles[name][k]
            edit(k, rec)
            logger.commit()
    return dst


def test_replay_metrics_equal_the_simulation(sim_log, tmp_path):
    path, sim_json = sim_log
    out = tmp_path / "r.json"
    assert main(["replay", str(path), "--json", str(out)]) == 0
    replayed = json.loads(out.read_text())
    assert replayed["controllers"] == sim_json["controllers"]
    assert replayed["case"] == "III" and replayed["duration"] == pytest.approx(0.6)


def test_check_passes_on_an_honest_log(sim_log, capsys):
    assert main(["replay", str(sim_log[0]), "--check"]) == 0
    # the sim writes the config's default level, compact: tau every tick, full records at view_hz = 10 Hz
    assert ("600 ticks re-run, tau identical bit for bit, tau_cmd, z2, z3 too on 6 full records"
            in capsys.readouterr().out)


def test_check_of_a_full_log(sim_log, tmp_path, capsys):
    full = rewrite(sim_log[0], tmp_path / "full.mcap", lambda k, rec: None)
    assert main(["replay", str(full), "--check"]) == 0
    assert "600 ticks re-run, tau_cmd, tau, z2, z3 identical bit for bit" in capsys.readouterr().out


def test_check_fails_naming_the_first_altered_tick_and_field(sim_log, tmp_path, capsys):
    def edit(k, rec):
        if k == 321:
            rec["z3"][0][4] = np.nextafter(rec["z3"][0][4], np.inf)  # one ulp

    altered = rewrite(sim_log[0], tmp_path / "altered.mcap", edit)
    assert main(["replay", str(altered), "--check"]) == 1
    assert "MISMATCH at tick 321 field z3[4]" in capsys.readouterr().err


def test_check_fails_when_an_input_was_altered(sim_log, tmp_path, capsys):
    def edit(k, rec):
        if k == 100:
            rec["q"][0][1] += 1e-6

    altered = rewrite(sim_log[0], tmp_path / "altered-q.mcap", edit)
    assert main(["replay", str(altered), "--check"]) == 1
    assert "MISMATCH at tick 100 field tau_cmd[" in capsys.readouterr().err


@pytest.mark.parametrize("content, text", [
    (b"", "empty"),
    (b"this is not an mcap file at all", "not an MCAP"),
])
def test_bad_files_exit_2(tmp_path, content, text, capsys):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    assert main(["replay", str(bad)]) == 2
    err = capsys.readouterr().err
    assert text in err and "Traceback" not in err and err.count("\n") == 1


def test_truncated_log_exit_2(sim_log, tmp_path, capsys):
    data = sim_log[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert main(["replay", str(cut)]) == 2
    assert "log-recover" in capsys.readouterr().err
