"""The fault matrix's lossy-bus rows: lost, late and error-framed feedback must end in tracking, not a fault.

Same pair as tests/test_fault_matrix.py (``stoftsmc simdrive`` + ``stoftsmc run`` at h = 1 ms on the
built-in bus, its thresholds for a loaded 2-core host), but the shipped law (``controller.law``
of demo.yaml, not the matrix's PD + gravity) tracking Case I for 3 s, with the simulated drive's
lossy bus (``stoftsmc simdrive --drop-burst`` etc., drivers/lossy.py). A real CAN bus loses and
delays frames; a controller that faults on a few missing samples is not safe on an arm. Each row:
exit 0 and the run's last state STOPPED (no FAULT event), every tick logged, the losses seen by the
daemon (stale-feedback ticks), and Case I tracked: MAE < 0.05 deg and MAXE < 0.5 deg on every joint
over the motion (the stop ramp left out), issue 22's bound for bursts of 4 every 250 SYNCs.

Each test prints its row (``-s``): fault | stale ticks | MAE / MAXE worst joint | log complete | exit.
"""

from __future__ import annotations

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.errors import LogFormatError
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.schema import FLAG_STALE_FEEDBACK, FLAG_STOP_RAMP

from .test_daemon_e2e import REPO, Sim, check_records, finish, log_files, state_events
from .test_fault_matrix import _config, _daemon, _row

SHIPPED_LAW = load_config(REPO / "config" / "demo.yaml").controller.law
MAE_DEG, MAXE_DEG = 0.05, 0.5


@pytest.mark.parametrize("fault, sim_options, min_stale", [
    ("no losses (reference row)", (), 0),
    ("TPDO bursts: 4 SYNCs of every 250, every drive", ("--drop-burst", "4/250"), 4),
    ("TPDOs dropped, p = 0.02 per drive and SYNC", ("--drop-probability", "0.02", "--lossy-seed", "1"), 10),
    ("TPDOs 1 ms late, p = 0.02 per drive and SYNC", ("--delay-probability", "0.02", "--delay-ms", "1",
                                                      "--lossy-seed", "2"), 10),
    ("error frames: every 100 SYNCs on every channel", ("--error-frame-every", "100"), 0),
])
def test_lossy_feedback_ends_in_tracking(tmp_path, fault, sim_options, min_stale):
    config = _config(tmp_path, **{"controller.law": SHIPPED_LAW})
    sim = Sim(config, *sim_options)
    try:
        code, out, err = finish(_daemon(config, tmp_path / "logs", "--duration", "3", "--case", "I"))
    finally:
        sim.stop()
    last = err.strip().splitlines()[-1:]
    try:
        run = read_log(log_files(out))
    except LogFormatError:                              # not one tick: the start-up gave up
        _row(fault, "no tick", "-", "no cycle records", code)
        raise AssertionError(f"exit {code} before the first tick: {last}") from None
    check_records(run)
    states = [e["data"]["state"] for e in state_events(run)]
    c = run.cycles
    stale = int(((c["flags"] & FLAG_STALE_FEEDBACK) != 0).sum())
    moving = (c["flags"] & FLAG_STOP_RAMP) == 0
    e = np.degrees(np.abs(c["e1"][moving]))
    mae, maxe = e.mean(axis=0), e.max(axis=0)
    j = int(np.argmax(maxe))
    _row(fault, f"{stale} stale ticks", f"MAE {mae.max():.4f} deg, MAXE {maxe[j]:.4f} deg (joint {j + 1})",
         f"yes, {run.n} records", code)
    print(f"MAE per joint (deg): {np.array2string(mae, precision=4)}; MAXE: {np.array2string(maxe, precision=4)}")
    assert code == 0 and "FAULT" not in states, last
    assert states[-1] == "STOPPED", states
    assert stale >= min_stale                            # the losses reached the daemon
    assert np.all(mae < MAE_DEG), mae
    assert np.all(maxe < MAXE_DEG), maxe
