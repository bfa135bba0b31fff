"""Crash safety: a SIGKILLed writer leaves a file readable to within 1 s; a dead parent gets a clean file."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from stoftsmc_base.errors import LogFormatError, RuntimeFault
from stoftsmc_daemon.log import CycleLogger, read_log

H = 1e-3  # s, 1 kHz


def _wait_gone(pid: int, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.02)
    raise AssertionError(f"process {pid} still alive")


def test_sigkilled_writer_leaves_every_tick_that_was_on_disk(tmp_path):
    path = tmp_path / "killed.mcap"
    lg = CycleLogger(path, {"case": "kill"}, flush_s=0.25).start()
    t0 = time.monotonic()
    k = 0
    while k < 1500:  # 1.5 s at 1 kHz on absolute deadlines
        lg.record["tick"][0], lg.record["t"][0] = k, k * H
        lg.record["q"][0] = np.sin(k * H + np.arange(6))
        lg.commit()
        k += 1
        delay = t0 + k * H - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    # what is on disk before the kill (whole chunks): a SIGKILL must lose none of it
    on_disk = int(read_log([path], allow_truncated=True).cycles["tick"][-1])
    os.kill(lg.writer_pid, signal.SIGKILL)
    with pytest.raises(RuntimeFault, match="log-recover"):
        lg.close()
    with pytest.raises(LogFormatError, match="truncated.*log-recover"):
        read_log([path])
    run = read_log([path], allow_truncated=True)
    last = int(run.cycles["tick"][-1])
    assert run.truncated == [str(path)]
    assert last >= on_disk, f"the kill lost ticks {last + 1}..{on_disk} that were on disk"
    assert (run.cycles["tick"] == np.arange(last + 1)).all()


def test_parent_death_lets_writer_finish_the_file(tmp_path):
    path = tmp_path / "orphan.mcap"
    script = textwrap.dedent(f"""
        import os, signal
        from stoftsmc_daemon.log import CycleLogger
        lg = CycleLogger({str(path)!r}, {{"case": "orphan"}}).start()
        for k in range(700):
            lg.record["tick"][0], lg.record["t"][0] = k, k * 1e-3
            lg.commit()
        print(lg.writer_pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    _wait_gone(int(proc.stdout.split()[0]))
    run = read_log([path])  # strict: complete file, footer and all
    assert run.n == 700 and run.config == {"case": "orphan"}
