"""A dead log writer: seen by health() within DEAD_AFTER_NS, the ticks after it and an event reach a last,
complete file, and the series replays."""

import os
import signal
import time

import numpy as np
import pytest

from stoftsmc_base.errors import RuntimeFault
from stoftsmc_daemon.log import CycleLogger, read_log
from stoftsmc_daemon.log.logger import DEAD_AFTER_NS, STATUS_WRITER_DEAD, STOP_STATUSES
from stoftsmc_daemon.log.ring import STATUS_OK

H = 1e-3


def _commit(lg, k):
    lg.record["tick"][0], lg.record["t"][0] = k, k * H
    lg.record["q"][0] = np.sin(k * H + np.arange(6))
    lg.ctrl_state[:] = k  # stands for the controller state after tick k
    lg.ctrl_steps[0] = k + 1
    lg.commit()


def test_dead_writer_is_detected_and_the_rest_is_salvaged(tmp_path):
    lg = CycleLogger(tmp_path, {"case": "dead"}, level="compact", flush_s=0.05, state_rows=("a", "b")).start()
    for k in range(600):
        _commit(lg, k)
        if k % 20 == 0:
            time.sleep(0.02)  # the writer takes and flushes as it would at 1 kHz
    time.sleep(0.2)
    beat = lg._prod.writer_beat_ns()
    assert lg.health(time.monotonic_ns()) == STATUS_OK and beat > 0
    os.kill(lg.writer_pid, signal.SIGKILL)
    lg._proc.wait()
    last_beat = lg._prod.writer_beat_ns()
    # judged on the heartbeat: not before DEAD_AFTER_NS (0.5 s) has passed, dead right after
    assert lg.health(last_beat + DEAD_AFTER_NS // 2) == STATUS_OK
    assert lg.health(last_beat + DEAD_AFTER_NS + 1) == STATUS_WRITER_DEAD in STOP_STATUSES
    assert "log writer exited (exit code -9)" in lg.health_reason(STATUS_WRITER_DEAD)
    for k in range(600, 800):  # the caller's controlled stop goes on committing into the ring
        _commit(lg, k)
    with pytest.raises(RuntimeFault, match="truncated.*holds the ticks still in the ring"):
        lg.close()
    files = sorted(str(p) for p in tmp_path.iterdir())
    assert len(files) == 2 and files[1].endswith("-0002.mcap")
    tail = read_log([files[1]])  # the salvage file is complete and stands alone
    assert tail.cycles["tick"][-1] == 799
    assert tail.events[-1]["kind"] == "log_writer_dead" and tail.events[-1]["tick"] == 799
    whole = read_log(files, allow_truncated=True)
    ticks = whole.cycles["tick"]
    assert ticks[0] == 0 and ticks[-1] == 799 and (np.diff(ticks) > 0).all()
    # what the writer had taken but not flushed is lost, as one range: file 1 holds 0..a, the salvage a+1+gap..799
    first = read_log([files[0]], allow_truncated=True).cycles["tick"]
    assert (first == np.arange(len(first))).all()
    assert (tail.cycles["tick"] == np.arange(tail.cycles["tick"][0], 800)).all()
    assert len(ticks) == len(first) + len(tail.cycles["tick"])
    resume = tail.meta["resume"]  # the state after the last row the dead writer took
    assert resume["after_tick"] == tail.cycles["tick"][0] - 1 and resume["state"]["a"][0] == resume["after_tick"]
    assert list(resume["state"]) == ["a", "b"]  # the rows under the names the logger was given
