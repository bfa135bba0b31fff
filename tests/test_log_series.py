"""Long runs are one run: a rotated series with retention replays bit for bit from whatever files remain."""

import os

import numpy as np
import pytest

from stoftsmc_base.errors import LogFormatError
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.space import prune
from tests.helpers.configs import UR5


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    d = tmp_path_factory.mktemp("series")
    cfg = d / "c.yaml"
    # a new file every second, at most 0.5 MB kept: of a 10 s run only the newest files survive
    cfg.write_text(f"base: {UR5}\nlog: {{rotate_s: 1, max_total_mb: 0.5, min_free_mb: 0}}\n")
    out = d / "logs"
    out.mkdir()
    assert main(["sim", "--config", str(cfg), "--case", "I", "--duration", "10", "--out", str(out / "s.mcap")]) == 0
    return out


def test_retention_keeps_the_newest_files_within_the_limit(series):
    names = sorted(os.listdir(series))
    total = sum(os.path.getsize(series / n) for n in names)
    assert names[-1] == "s-0010.mcap" and "s.mcap" not in names  # the oldest (first) file went first
    assert 2 <= len(names) < 10 and total <= 0.5e6 + max(os.path.getsize(series / n) for n in names)
    idx = [int(n[2:6]) for n in names]
    assert idx == list(range(idx[0], 11))  # what remains is consecutive, up to the last file


def test_what_remains_replays_bit_for_bit(series, capsys):
    run = read_log(series)  # a folder is one run
    assert run.level == "compact" and run.meta["file_index"] > 1 and run.meta["resume"] is not None
    assert run.cycles["tick"][-1] == 9999 and (np.diff(run.cycles["tick"]) == 1).all()
    assert main(["replay", str(series), "--check"]) == 0
    out = capsys.readouterr().out
    assert f"controller state on {len(os.listdir(series)) - 1} file boundaries" in out
    assert f"{run.n} ticks re-run, tau identical bit for bit" in out


def test_one_file_alone_replays_from_its_resume_state(series, capsys):
    middle = sorted(series.iterdir())[1]
    assert main(["replay", str(middle), "--check"]) == 0
    assert "1000 ticks re-run, tau identical bit for bit" in capsys.readouterr().out


def test_a_time_range_selects_whole_files(series):
    first = read_log(series).cycles["t"][0]
    run = read_log(series, t_range=(first + 1.5, first + 1.6))
    assert run.n == 1000 and run.cycles["t"][0] == pytest.approx(first + 1.0)
    with pytest.raises(LogFormatError, match="no ticks between"):
        read_log(series, t_range=(100.0, None))


def test_a_folder_with_two_runs_is_refused(series, tmp_path):
    for n in sorted(os.listdir(series))[-2:]:
        (tmp_path / n).write_bytes((series / n).read_bytes())
    assert main(["sim", "--config", str(UR5), "--case", "I", "--duration", "0.05", "--out", str(tmp_path / "other.mcap")]) == 0
    with pytest.raises(LogFormatError, match="2 runs given"):
        read_log(tmp_path)


def test_prune_deletes_oldest_first_by_size_and_age(tmp_path):
    for i, age in enumerate((500, 400, 300, 200, 100)):
        p = tmp_path / f"run-{i}.mcap"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1e9 - age, 1e9 - age))
    pat = [str(tmp_path / "run-*.mcap")]
    assert prune(pat, None, 0.0035, None, now=1e9) == [str(tmp_path / "run-0.mcap"), str(tmp_path / "run-1.mcap")]
    assert prune(pat, str(tmp_path / "run-2.mcap"), None, 150, now=1e9) == [str(tmp_path / "run-3.mcap")]
    assert sorted(os.listdir(tmp_path)) == ["run-2.mcap", "run-4.mcap"]  # the kept (current) file survives


def test_log_export_rebuilds_full_records_equal_to_the_logged_views(series, tmp_path, capsys):
    out = tmp_path / "full.mcap"
    assert main(["log-export", str(series), "--full", str(out)]) == 0
    full, compact = read_log(out), read_log(series)
    assert full.level == "full" and full.n == compact.n
    for name in ("tick", "q", "v", "tau", "flags", "e1"):  # stored fields copied bit for bit
        assert full.cycles[name].tobytes() == compact.cycles[name].tobytes()
    at = np.searchsorted(full.cycles["tick"], compact.views["tick"])
    for name in ("z2", "z3", "tau_cmd", "s"):  # derived ones equal the full records logged at view_hz
        assert full.cycles[name][at].tobytes() == compact.views[name].tobytes()
    assert main(["replay", str(out), "--check"]) == 0
    assert "tau_cmd, tau, z2, z3 identical bit for bit" in capsys.readouterr().out
    assert main(["log-export", str(series), "--full", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_log_recover_of_a_folder_gives_a_series_that_replays(series, tmp_path, capsys):
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    names = sorted(os.listdir(series))
    for n in names:
        data = (series / n).read_bytes()
        (damaged / n).write_bytes(data if n != names[-1] else data[: len(data) * 2 // 3])  # writer killed
    with pytest.raises(LogFormatError, match="truncated"):
        read_log(damaged)
    fixed = tmp_path / "fixed"
    assert main(["log-recover", str(damaged), str(fixed)]) == 0
    assert sorted(os.listdir(fixed)) == names
    run = read_log(fixed)
    assert 0 < run.n < read_log(series).n
    assert main(["replay", str(fixed), "--check"]) == 0
    assert f"{run.n} ticks re-run, tau identical bit for bit" in capsys.readouterr().out
