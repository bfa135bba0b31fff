"""The controller state a log carries so that replay can start at any file of a rotated series.

The state block is the rows that persist from tick to tick, in the order of
:meth:`~.control.controller.Controller.state_block`: the controller's common ones (``z2, z3,
q_prev, tau_prev, age``: observer state, the position the last step ran on, the torque last
output for the rate limit, the periods since the STO's last correction), then the law's own
(:attr:`~.control.laws.law.Law.state`: the DEM's previous tick, the compensated laws' torque
pipeline, a new law's rows). The run description carries its spec (:func:`block_spec`); the
logger is given its row names and sizes its ring rows from them; after each tick
:class:`StateCopier` puts the block and the step count into the ring row, and the writer puts
the block after a file's last tick into the next file's ``/stoftsmc/config`` as ``resume``,
each row under its name.

Logs written before the rows had names carry ``state`` as a list of rows in the old buffer
layout, :data:`LEGACY_LAYOUT` (8 rows; 6 before ``tau_prev`` and ``age``); they still restore.
"""

from __future__ import annotations

import numpy as np

from stoftsmc_base.errors import LogFormatError

from .control.controller import Controller
from .log.schema import N_JOINTS

#: The unnamed resume state of older logs, row by row: a common row's name, or the index of the
#: law's own persistent row that sat there (the DEM's e2/a_ref/drift rows, the compensated laws'
#: pipeline and the elastic law's rows all occupied these three rows, in their declared order).
LEGACY_LAYOUT: tuple[str | int, ...] = ("z2", "z3", "q_prev", 0, 1, 2, "tau_prev", "age")


def block_spec(law: str) -> dict:
    """What the run description says of the state block: its rows (name, unit) in order, and the joints."""
    return {"rows": [{"name": r.name, "unit": r.unit} for r in Controller.state_block(law)], "joints": N_JOINTS}


def row_names(spec: dict) -> tuple[str, ...]:
    """The row names of a :func:`block_spec`, in order (what the logger is given)."""
    return tuple(str(r["name"]) for r in spec["rows"])


def _views(ctrl: Controller) -> dict[str, np.ndarray]:
    """The controller's persistent rows by name (views into its buffers)."""
    common, own = ctrl.persistent()
    names = [r.name for r in Controller.state_block(type(ctrl.law))]
    return dict(zip(names, [*common, *own]))


class StateCopier:
    """``copier()`` after each ``ctrl.step``: the state into the logger's row. [RT: two copies, no allocation]"""

    def __init__(self, logger, ctrl: Controller):
        names = tuple(r.name for r in Controller.state_block(type(ctrl.law)))
        if tuple(logger.state_rows) != names:
            raise ValueError(f"the logger's state rows {list(logger.state_rows)} are not law {ctrl.law_name}'s "
                             f"{list(names)}")
        self._common, self._own = ctrl.persistent()
        dst, c = logger.ctrl_state, len(self._common)
        self._dst_common, self._dst_own = dst[:c], dst[c:]
        self._steps = logger.ctrl_steps
        self._ctrl = ctrl

    def __call__(self) -> None:
        np.copyto(self._dst_common, self._common)
        if len(self._own):   # a law without persistent rows of its own: one copy
            np.copyto(self._dst_own, self._own)
        self._steps[0] = self._ctrl.k


def _logged(ctrl: Controller, resume: dict) -> dict[str, np.ndarray]:
    """The logged state rows by name (an older log's unnamed rows mapped by :data:`LEGACY_LAYOUT`)."""
    state = resume["state"]
    if isinstance(state, dict):
        rows = {str(k): np.array([float(x) for x in v], dtype=np.float64) for k, v in state.items()}
        here = set(_views(ctrl))
        if set(rows) != here:
            raise LogFormatError(f"/stoftsmc/config resume: state rows {sorted(rows)}, but law {ctrl.law_name} "
                                 f"keeps {sorted(here)} (its state changed since the log was written)")
        return rows
    own = [r.name for r in type(ctrl.law).state if r.persists]
    out = {}
    for slot, row in zip(LEGACY_LAYOUT, state):
        name = slot if isinstance(slot, str) else (own[slot] if slot < len(own) else None)
        if name is not None:   # a row the law did not use (zeros) is dropped
            out[name] = np.array([float(x) for x in row], dtype=np.float64)
    return out


def restore(ctrl: Controller, resume: dict) -> None:
    """Put ``ctrl`` into the state a file's ``resume`` names (the state after ``resume['after_tick']``)."""
    logged = _logged(ctrl, resume)
    ctrl.reset(np.zeros(ctrl.n))
    views = _views(ctrl)
    for name, row in logged.items():   # a log before tau_prev and age carries 6 rows: those stay 0
        views[name][:] = row
    ctrl.k = int(resume["steps"])


def state_differs(ctrl: Controller, resume: dict) -> str | None:
    """None if ``ctrl``'s state is bit for bit the logged ``resume`` state, else which row/joint differs."""
    if ctrl.k != int(resume["steps"]):
        return f"step count {ctrl.k} != logged {resume['steps']}"
    views = _views(ctrl)
    for name, logged in _logged(ctrl, resume).items():
        now = np.ascontiguousarray(views[name])
        bad = np.flatnonzero(now.view(np.int64) != logged.view(np.int64))
        if len(bad):
            j = bad[0]
            return f"state row {name} joint {j}: logged {logged[j]!r}, re-run {now[j]!r}"
    return None
