"""The controller state a log carries so that replay can start at any file of a rotated series.

After each tick the tick copies the controller's persistent rows (``ZS2, ZS3, QPREV,
E2PREV, ARPREV, DRIFTPREV, TAUPREV, AGE`` of :mod:`stoftsmc_daemon.control.law_kernels`: observer
state, previous q for the difference velocity, the DEM's previous tick or the compensated
laws' pipeline, the torque last output for the rate limit, the periods since the STO's last
correction) and its
step count into the ring row; the writer puts the state after a file's last tick
into the next file's ``/stoftsmc/config`` as ``resume``.
"""

from __future__ import annotations

import numpy as np

from .control import law_kernels as K
from .log.schema import STATE_ROWS

STATE = slice(K.ZS2, K.AGE + 1)
if STATE.stop - STATE.start != STATE_ROWS:  # pragma: no cover - a kernels layout change must update the log
    raise ImportError("log.schema.STATE_ROWS does not match the controller's persistent rows")


class StateCopier:
    """``copier()`` after each ``ctrl.step``: the state into the logger's row. [RT: two copies, no allocation]"""

    def __init__(self, logger, ctrl):
        self._dst = logger.ctrl_state
        self._src = ctrl.buf[STATE]
        self._steps = logger.ctrl_steps
        self._ctrl = ctrl

    def __call__(self) -> None:
        np.copyto(self._dst, self._src)
        self._steps[0] = self._ctrl.k


def restore(ctrl, resume: dict) -> None:
    """Put ``ctrl`` into the state a file's ``resume`` names (the state after ``resume['after_tick']``)."""
    ctrl.reset(np.zeros(ctrl.n))
    rows = np.array([[float(x) for x in row] for row in resume["state"]], dtype=np.float64)
    ctrl.buf[STATE.start:STATE.start + len(rows)] = rows   # a log before TAUPREV and AGE carries 6 rows
    ctrl.k = int(resume["steps"])


def state_differs(ctrl, resume: dict) -> str | None:
    """None if ``ctrl``'s state is bit for bit the logged ``resume`` state, else which row/joint differs."""
    logged = np.array([[float(x) for x in row] for row in resume["state"]], dtype=np.float64)
    now = np.ascontiguousarray(ctrl.buf[STATE])
    bad = np.argwhere(now.view(np.int64) != logged.view(np.int64))
    if ctrl.k != int(resume["steps"]):
        return f"step count {ctrl.k} != logged {resume['steps']}"
    if len(bad):
        r, j = bad[0]
        return f"state row {r} joint {j}: logged {logged[r, j]!r}, re-run {now[r, j]!r}"
    return None
