"""Re-running the logged controller on the logged inputs: the one loop behind ``replay --check``,
``log-export --full`` and the figures of a compact log.

The caller builds the controller from the log's config (:mod:`stoftsmc_daemon.replay_check` does,
so every user re-runs the same law with the same gains). The run starts from the
first file's ``resume`` state when the series does not start at the run's first
file (retention deleted the oldest), else from the logged initial observer state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .controller_state import restore, state_differs
from .log.reader import LoggedRun
from .log.schema import DERIVED_FIELDS, FLAG_STALE_JOINT_SHIFT, LAW_FIELDS
from .logged_gains import logged_switches

#: what one re-run tick yields, per joint: the applied torque and every derived field
OUTPUTS = ("tau", *DERIVED_FIELDS)


@dataclass
class Rerun:
    """out: field -> (n, joints) re-run values; state_mismatch: (row, text) at the first file boundary whose
    logged controller state differs from the re-run's, else None."""

    out: dict
    n: int
    state_mismatch: tuple | None = None


def start(run: LoggedRun, ctrl) -> None:
    """Put ``ctrl`` in the state before the log's first row."""
    resume = run.meta.get("resume")
    if resume:
        restore(ctrl, resume)
        return
    c = run.cycles
    obs = run.config.get("initial_observer") or {}
    z2 = obs.get("z2", c["z2"][0] if np.isfinite(c["z2"][0]).all() else np.zeros(c["q"].shape[1]))
    z3 = obs.get("z3", c["z3"][0] if np.isfinite(c["z3"][0]).all() else np.zeros(c["q"].shape[1]))
    ctrl.reset(c["q"][0], np.asarray(z2, dtype=np.float64), np.asarray(z3, dtype=np.float64))


def rerun(run: LoggedRun, ctrl, n: int | None = None, progress=None) -> Rerun:
    """Step ``ctrl`` over the first ``n`` logged ticks (all by default) on the logged q, v and references,
    with the run's periods (from the tick indices: an overrun's skipped ticks) and stale joints (flags).

    At each later file's start the re-run's state is compared with the logged ``resume``; where ticks
    are missing before the file, the re-run restarts from it instead. A logged gain switch
    (:mod:`.logged_gains`) is applied before the step of the tick it took effect.
    """
    c = run.cycles
    n = len(c["tick"]) if n is None else n
    start(run, ctrl)
    switches = logged_switches(run, ctrl, c["tick"][:n])   # set_gains on the command port
    boundaries = {i: r for i, r in run.resumes if i < n}
    q, v, qr, vr, ar = c["q"], c["v"], c["q_ref"], c["v_ref"], c["a_ref"]
    got = {name: np.empty((n, q.shape[1])) for name in OUTPUTS}
    out = ctrl.out
    mismatch = None
    ticks = c["tick"]
    periods = np.ones(n, dtype=np.int64)
    periods[1:] = np.maximum(np.diff(ticks[:n]), 1)
    bits = np.asarray(c["flags"][:n], dtype=np.int64) >> FLAG_STALE_JOINT_SHIFT
    stale = ((bits[:, None] >> np.arange(q.shape[1])) & 1).astype(np.bool_)
    for k in range(n):
        if k in boundaries:
            if ticks[k] != ticks[k - 1] + 1:
                restore(ctrl, boundaries[k])  # ticks lost before this file (a dead writer's unflushed chunk)
                after = boundaries[k].get("after_tick")
                if after is not None:         # the periods since the tick the state is from
                    periods[k] = max(int(ticks[k]) - int(after), 1)
            elif mismatch is None:
                why = state_differs(ctrl, boundaries[k])
                if why:
                    mismatch = (k, why)
        if k in switches:
            switches[k].apply()
        ctrl.step(q[k], v[k], qr[k], vr[k], ar[k], int(periods[k]), stale[k])
        for name in OUTPUTS:
            got[name][k] = getattr(out, name)
        if progress is not None:
            progress(k)
    return Rerun(got, n, mismatch)


def complete(run: LoggedRun, ctrl, progress=None) -> LoggedRun:
    """Fill a compact log's :data:`~.schema.LAW_FIELDS` by re-running the law; a full log is returned as is.

    ``tau`` stays the logged (applied) torque. The re-run stops at the first tick gap when the
    velocity is a difference quotient (a skipped tick changes its time base); later rows keep NaN.
    """
    if run.derived:
        return run
    c = run.cycles
    n = len(c["tick"])
    gaps = np.nonzero(np.diff(c["tick"]) != 1)[0]
    if gaps.size and run.config.get("velocity_source") == "difference":
        n = int(gaps[0]) + 1
    r = rerun(run, ctrl, n, progress)
    for name in LAW_FIELDS:
        c[name][:n] = r.out[name]
    run.derived = True
    return run
