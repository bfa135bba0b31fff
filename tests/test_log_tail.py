"""The report's read of a run's last seconds (log.tail): the same records as the whole read, only the window."""

import time

import numpy as np
import pytest

from stoftsmc_daemon.cli.run import summarize_log
from stoftsmc_daemon.log import CycleLogger, read_log
from stoftsmc_daemon.log.tail import read_tail

H = 1e-3
N = 3000     # ticks, t = k ms: six files of 500 ticks (rotate_s = 0.5)


def _run(directory, level):
    with CycleLogger(directory, {"law": "pd-gravity"}, drop_when_full=False, rotate_s=0.5, level=level) as lg:
        for k in range(N):
            lg.record["tick"][0], lg.record["t"][0] = k, k * H
            lg.record["q"][0] = k
            lg.record["q_ref"][0] = 2 * k
            lg.record["e1"][0] = k          # as the law's q_ref - q; a compact log stores q_ref and q only
            lg.record["tau"][0] = -k
            lg.commit()
            if k % 100 == 0:
                time.sleep(0.003)  # let the writer close chunks (rotation acts per chunk)
    return lg.close()


@pytest.mark.parametrize("level", ["full", "compact"])
def test_the_tail_is_the_runs_last_seconds_across_its_files_as_the_whole_read_has_them(tmp_path, level):
    files = _run(str(tmp_path), level)
    assert len(files) == 6
    whole = read_log(files).cycles
    rows, config, is_whole = read_tail(files, 0.8)
    assert config == {"law": "pd-gravity"} and not is_whole
    first = int(rows["tick"][0])
    # the window: log time from the last tick's (2.999 s) less 0.8 s, so tick 2199 on, in file 5 of 6. A
    # full log has a message per tick; a compact one a block per writer pass, stamped with its first
    # tick's time, and a block that began before the window is left out (here file 6 starts one).
    assert first == 2199 if level == "full" else 2199 <= first <= 2500
    assert (rows["tick"] == np.arange(first, N)).all()             # contiguous to the end
    for name in ("q", "q_ref", "e1", "tau", "flags", "wake_late_ns"):
        assert np.array_equal(rows[name], whole[name][first:], equal_nan=True), name
    assert (rows["e1"][:, 0] == np.arange(first, N)).all()            # in compact rebuilt as q_ref - q
    rows, _, is_whole = read_tail(files, 10.0)
    assert is_whole and (rows["tick"] == np.arange(N)).all()


def test_the_report_says_when_its_figures_are_the_runs_last_seconds(tmp_path):
    files = _run(str(tmp_path), "compact")
    timing, table = summarize_log(files, None)                         # 60 s: the whole 3 s run
    assert timing.startswith("timing (us, median / p99 / max): ")
    assert table.startswith(f"Table 2 metrics over {N} tracking ticks:\n| controller |")
    timing, table = summarize_log(files, 2900, seconds=0.8)           # the stop began at tick 2900
    rows, _, _ = read_tail(files, 0.8)
    n = int((rows["tick"] < 2900).sum())
    assert 0 < n <= 701
    assert timing.splitlines()[0] == ("figures of the run's last 0.8 s of log (a longer run is not read whole "
                                      "at exit):")
    assert table.startswith(f"Table 2 metrics over {n} tracking ticks (the run's last 0.8 s):\n| controller |")
    assert "\n| pd-gravity | " in table                                    # the law the log names
