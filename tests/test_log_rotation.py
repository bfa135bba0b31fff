"""Rotation: files that sort, each standing alone with its config, reading back as one run without gaps or dups."""

import os
import time

import numpy as np
import pytest

from stoftsmc_base.errors import LogFormatError
from stoftsmc_daemon.log import CycleLogger, read_log

H = 1e-3


def _run(directory, n, **kw):
    with CycleLogger(directory, {"case": "rot"}, drop_when_full=False, **kw) as lg:
        for k in range(n):
            lg.record["tick"][0], lg.record["t"][0] = k, k * H
            lg.record["q"][0] = k
            lg.commit()
            if k % 100 == 0:
                time.sleep(0.003)  # give the writer time to close chunks (size rotation acts per chunk)
    return lg.close()


def test_time_rotation_series_reads_back_as_one(tmp_path):
    files = _run(str(tmp_path), 3000, rotate_s=0.5)
    assert len(files) == 6
    assert files == sorted(files) and sorted(os.listdir(tmp_path)) == [os.path.basename(f) for f in files]
    assert all(os.path.basename(f).startswith("run-") and f.endswith(f"-{i + 1:04d}.mcap") for i, f in enumerate(files))
    for i, f in enumerate(files):  # each file stands alone, with its config and exactly its 500 ticks
        part = read_log([f])
        assert part.config == {"case": "rot"} and part.meta["file_index"] == i + 1
        assert (part.cycles["tick"] == np.arange(500 * i, 500 * (i + 1))).all()
    run = read_log(list(reversed(files)))  # any order in, name order used
    assert (run.cycles["tick"] == np.arange(3000)).all()
    assert (run.cycles["q"][:, 0] == np.arange(3000)).all()


def test_size_rotation_loses_and_duplicates_nothing(tmp_path):
    # 8 batches of 500 ticks, each waited on until the writer has written it out (a new file or a
    # bigger one on disk): size rotation acts per chunk, so the chunks are there to rotate at
    with CycleLogger(str(tmp_path), {"case": "rot"}, drop_when_full=False, rotate_mb=0.02, flush_s=0.005) as lg:
        for k in range(4000):
            lg.record["tick"][0], lg.record["t"][0] = k, k * H
            lg.record["q"][0] = k
            lg.commit()
            if k % 500 == 499:
                before = {p.name: p.stat().st_size for p in tmp_path.iterdir()}
                t_end = time.monotonic() + 30
                while {p.name: p.stat().st_size for p in tmp_path.iterdir()} == before and time.monotonic() < t_end:
                    time.sleep(0.005)
    files = lg.close()
    assert len(files) >= 2     # (here: 5; compressed, a 500-tick chunk of this data is ~6 kB)
    # a file closes at the first chunk that takes it to rotate_mb: all but the last reach it
    assert all(os.path.getsize(f) >= 0.02e6 for f in files[:-1])
    run = read_log(files)
    assert (run.cycles["tick"] == np.arange(4000)).all()


def test_missing_middle_file_is_reported(tmp_path):
    files = _run(str(tmp_path), 1500, rotate_s=0.5)
    with pytest.raises(LogFormatError, match="missing"):
        read_log([files[0], files[2]])
    with pytest.raises(LogFormatError):
        read_log([files[0], files[0]])
