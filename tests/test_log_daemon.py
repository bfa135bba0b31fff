"""The daemon and its log writer: a SIGKILLed writer ends the run in a controlled stop whose ticks, and the
cause, reach a last complete file."""

import os
import signal

import numpy as np
import pytest

from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_OVERRUN
from tests.helpers.daemon_run import START_TIMEOUT, Notify, Sim, daemon_config, finish, start_daemon
from tests.helpers.daemon_run import writer_of_daemon as _writer_of


@pytest.mark.slow
def test_killed_writer_gives_a_controlled_stop_and_a_salvaged_last_file(tmp_path):
    # holding (Case II) with relaxation 0.5: late feedback on a loaded host must not end the run first
    # the paper's law: sto-ftsmc-dc at lambda 0.5 is unstable on joint 6 (its motor inertia is not modelled)
    config = daemon_config(tmp_path)      # PD + gravity: the daemon must still be running when its writer dies
    sim = Sim(config, "--case", "II")
    notify = Notify()
    try:
        proc = start_daemon(config, tmp_path / "logs", "--case", "II", notify=notify)
        assert notify.wait_for(b"READY=1", START_TIMEOUT), "no READY=1 from the daemon"
        # still running after 1 s (no STOPPING=1: watchdog pings only), so the stop below is the writer's
        assert not notify.wait_for(b"STOPPING=1", 1.0) and proc.poll() is None, \
            f"the daemon stopped before the writer was killed: {finish(proc)[2]}"
        os.kill(_writer_of(proc.pid), signal.SIGKILL)
        assert notify.wait_for(b"STOPPING=1", 60)
        code, _out, err = finish(proc)
    finally:
        sim.stop()
    assert code == 1, err
    assert "log writer exited (exit code -9)" in err.strip().splitlines()[-1]
    files = sorted(str(p) for p in (tmp_path / "logs").iterdir())
    assert len(files) == 2
    last = read_log([files[1]])  # complete: the tick process wrote it after the writer died
    kinds = [(e["kind"], e.get("data", {}).get("state")) for e in last.events]
    assert ("state", "STOPPING") in kinds and ("state", "STOPPED") in kinds and kinds[-1][0] == "log_writer_dead"
    stopping = next(e for e in last.events if e.get("data", {}).get("state") == "STOPPING")
    assert "log writer exited" in stopping["reason"]
    stopped = next(e for e in last.events if e.get("data", {}).get("state") == "STOPPED")
    run = read_log(files, allow_truncated=True)
    ticks = run.cycles["tick"]
    assert (np.diff(ticks) > 0).all()
    # every stop tick is logged, or was skipped after an overrun (the next record says so)
    in_stop = (ticks >= stopping["tick"]) & (ticks <= stopped["tick"])
    assert ticks[in_stop][0] == stopping["tick"] and ticks[in_stop][-1] == stopped["tick"]
    gaps = np.nonzero(np.diff(ticks[in_stop]) > 1)[0]
    assert (run.cycles["flags"][in_stop][gaps + 1] & FLAG_OVERRUN != 0).all()
