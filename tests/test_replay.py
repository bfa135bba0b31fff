"""replay: metrics from a log, and --check re-running the controller bit for bit."""

import json
import re

import numpy as np
import pytest
import yaml

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.log import read_log
from tests.helpers.configs import REPO, UR5
from tests.helpers.tamper import block_value, cycle_value, gain, tamper


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    path = d / "sim.mcap"
    js = d / "sim.json"
    assert main(["sim", "--config", str(UR5), "--case", "III", "--duration", "0.6",
                 "--out", str(path), "--json", str(js)]) == 0
    return path, json.loads(js.read_text())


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


@pytest.fixture(scope="module")
def full_log(tmp_path_factory):
    """A full-level log written by ``stoftsmc sim`` itself (no re-run filled any field)."""
    d = tmp_path_factory.mktemp("replay-full")
    cfg = yaml.safe_load(UR5.read_text())
    cfg["log"]["level"] = "full"
    (d / "full.yaml").write_text(yaml.safe_dump(cfg))
    path = d / "full.mcap"
    assert main(["sim", "--config", str(d / "full.yaml"), "--case", "III", "--duration", "0.6",
                 "--out", str(path)]) == 0
    assert read_log([str(path)]).level == "full"
    return path


MISMATCH = re.compile(r"MISMATCH at tick (\d+) field (\w+)\[(\d)\]: logged (\S+), re-run (\S+)$")


def mismatch(err: str) -> tuple[int, str, int, float, float]:
    """The one-line verdict's tick, field, joint and both values, as plain numbers."""
    m = MISMATCH.search(err.strip().splitlines()[-1])
    assert m, err
    return int(m[1]), m[2], int(m[3]), float(m[4]), float(m[5])


def test_check_of_a_full_log(full_log, capsys):
    assert main(["replay", str(full_log), "--check"]) == 0
    assert "600 ticks re-run, tau_cmd, tau, z2, z3 identical bit for bit" in capsys.readouterr().out


def test_check_fails_naming_the_first_altered_tick_and_field(full_log, tmp_path, capsys):
    before = read_log([str(full_log)]).cycles["z3"][321, 4]
    edit = cycle_value(321, "z3", 4, lambda v: np.nextafter(v, np.inf))    # one ulp
    tamper(full_log, tmp_path / "altered.mcap", edit)
    assert edit.done == [321]
    assert main(["replay", str(tmp_path / "altered.mcap"), "--check"]) == 1
    err = capsys.readouterr().err
    assert "np.float64" not in err and err.count("\n") == 1
    assert mismatch(err) == (321, "z3", 4, float(np.nextafter(before, np.inf)), float(before))


def test_check_fails_when_an_input_was_altered(full_log, tmp_path, capsys):
    edit = cycle_value(100, "q", 1, lambda v: v + 1e-6)
    tamper(full_log, tmp_path / "altered-q.mcap", edit)
    assert main(["replay", str(tmp_path / "altered-q.mcap"), "--check"]) == 1
    tick, field, _j, _a, _b = mismatch(capsys.readouterr().err)
    assert (tick, field) == (100, "tau_cmd")


def test_check_fails_on_one_value_changed_in_a_compact_block(sim_log, tmp_path, capsys):
    log = read_log([str(sim_log[0])])
    assert log.level == "compact"
    edit = block_value(250, "tau", 2, lambda v: np.nextafter(v, -np.inf))
    tamper(sim_log[0], tmp_path / "block.mcap", edit)
    assert edit.done == [250]
    assert main(["replay", str(tmp_path / "block.mcap"), "--check"]) == 1
    tick, field, j, logged, rerun = mismatch(capsys.readouterr().err)
    assert (tick, field, j) == (250, "tau", 2)
    assert rerun == float(log.cycles["tau"][250, 2]) and logged == float(np.nextafter(rerun, -np.inf))


def test_check_fails_on_one_gain_changed_by_1e_6(sim_log, tmp_path, capsys):
    meta = read_log([str(sim_log[0])]).config
    gains = meta["gains"]
    # ur5.yaml's default law on its bending joints, and the surface gain C2 of its tuned set
    assert meta["law"] == "sto-ftsmc-ej" and meta["config"]["gains"][gains]["elastic"]["C2"] == 1.0
    tamper(sim_log[0], tmp_path / "gain.mcap", gain(("config", "config", "gains", gains, "elastic", "C2"),
                                                    lambda v: v + 1e-6))
    assert read_log([str(tmp_path / "gain.mcap")]).config["config"]["gains"][gains]["elastic"]["C2"] == 1.000001
    assert main(["replay", str(tmp_path / "gain.mcap"), "--check"]) == 1
    tick, field, _j, logged, rerun = mismatch(capsys.readouterr().err)
    assert field == "tau" and logged != rerun and tick < 600


def test_an_untouched_copy_still_checks(sim_log, tmp_path, capsys):
    # the tamper tool itself changes nothing it is not told to: the failures above are the edits'
    tamper(sim_log[0], tmp_path / "copy.mcap", lambda topic, data: data)
    assert main(["replay", str(tmp_path / "copy.mcap"), "--check"]) == 0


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


def test_check_passes_on_a_log_written_before_the_layout_and_law_changes(capsys):
    """tests/data/pre-layout-sim.mcap: `stoftsmc sim --config ur5 --case III --duration 0.3 --out F` at
    b283ad1 (schema 1, no q_true, the retired plant.position_sensor key, no per-joint stale bits)."""
    old = REPO / "tests" / "data" / "pre-layout-sim.mcap"
    assert read_log([str(old)]).config["config"]["plant"]["position_sensor"] == "motor"
    assert main(["replay", str(old), "--check"]) == 0
    assert "300 ticks re-run, tau identical bit for bit" in capsys.readouterr().out


def test_check_passes_from_the_unnamed_resume_state_of_a_log_written_before_laws_owned_their_state(capsys):
    """tests/data/pre-named-state-dem.mcap: the second file of `stoftsmc sim --config C --case II --duration 0.3
    --controller dem-ftsmc --out F` at 0a286d5 (C: ur5 with log.rotate_s 0.1). Its resume state is the old
    8 unnamed rows, the DEM's own three in the middle; the re-run starts from them."""
    old = REPO / "tests" / "data" / "pre-named-state-dem.mcap"
    run = read_log([str(old)])
    assert run.meta["file_index"] == 2 and len(run.meta["resume"]["state"]) == 8 and "state_block" not in run.config
    assert np.any(np.array(run.meta["resume"]["state"][3:6]) != 0.0)   # e2, a_ref and drift of tick 99
    assert main(["replay", str(old), "--check"]) == 0
    assert "100 ticks re-run, tau identical bit for bit" in capsys.readouterr().out
