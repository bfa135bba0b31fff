"""Re-run a logged run's controller on its logged inputs and compare bit for bit (``replay --check``).

The re-run builds the controller from the logged ``/stoftsmc/config`` (law, gain
set, velocity source, relaxation, h, torque limits, initial observer state),
feeds it the logged ``q``, ``v`` and references tick by tick, and compares
``tau_cmd``, ``tau``, ``z2`` and ``z3`` with the log by their bit patterns.
Bitwise agreement is expected because the run and the replay execute the same
compiled kernels and pinocchio calls on the same float64 inputs; JSON/CDR
round-trip float64 exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from stoftsmc_base.errors import LogFormatError

from .control.controller import Controller
from .control.laws import LAWS
from .log.schema import FLAG_FAULT, FLAG_STOP_RAMP
from .log_rerun import rerun
from .logged_config import logged_config
from .model import RobotModel, file_sha256
from .run_description import version_differences

CHECKED = ("tau_cmd", "tau", "z2", "z3")


@dataclass
class Verdict:
    """What :func:`check` found: ``ok`` (every compared tick identical), one line saying what was
    compared or where the first difference is, and warnings (other versions logged)."""

    ok: bool
    line: str
    warnings: list[str] = field(default_factory=list)


def logged_model(meta: dict):
    """The logged config and the robot model it names (the logged URDF path first)."""
    cfg = logged_config(meta)
    return cfg, RobotModel.of_robot(cfg.robot, _logged_urdf(meta, cfg))


def _logged_urdf(meta: dict, cfg) -> str:
    """The URDF the run used: its logged absolute path while that file exists there, else the
    config's ``robot.urdf`` (a shipped robot's name, or a path), as on another machine or after
    the writer's checkout moved. :func:`logged_controller`'s sha256 check tells whether it is the
    same file."""
    logged = meta.get("urdf_path")
    return logged if logged and Path(logged).is_file() else cfg.robot.urdf


def logged_controller(meta: dict) -> Controller:
    """The logged run's controller, built as the run built it; LogFormatError when this build cannot."""
    cfg, model = logged_model(meta)
    if meta.get("urdf_sha256") and file_sha256(model.urdf_path) != meta["urdf_sha256"]:
        raise LogFormatError(f"{model.urdf_path}: URDF differs from the logged one (sha256 mismatch); cannot re-run")
    if meta["law"] not in LAWS:
        raise LogFormatError(f"logged law {meta['law']!r} is not in this build's law table "
                             f"(have {', '.join(LAWS)}); cannot re-run")
    cfg = cfg.with_controller(velocity_source=meta.get("velocity_source", cfg.controller.velocity_source),
                              relaxation=meta.get("relaxation", cfg.controller.relaxation),
                              actuation_delay_ticks=meta.get("actuation_delay_ticks",
                                                             cfg.controller.actuation_delay_ticks))
    return Controller.from_config(cfg, model, law=meta["law"], gains=meta["gains"])


def check(log, meta: dict, progress=None) -> Verdict:
    """Re-run the logged controller on the logged inputs and compare bit for bit.

    A compact log holds tau on every tick, the full record on its view ticks and the
    controller state at each file start: all three are compared. ``progress(k)`` is called
    as the re-run goes (None: silent).
    """
    c = log.cycles
    ctrl = logged_controller(meta)
    warnings = []
    if differ := version_differences(meta.get("versions")):
        # a warning, not a failure: the comparison below decides; a difference explains a mismatch
        warnings.append(f"logged with other versions: {'; '.join(differ)}")
    # A fault tick's record holds the zero actually commanded, not the law's output: stop there.
    # Stale feedback and overruns change nothing for the law (it ran on the logged inputs);
    # stop-ramp ticks log the law's tau_cmd and a scaled tau, so tau is not compared there.
    faults = np.nonzero(c["flags"] & FLAG_FAULT)[0]
    n = int(faults[0]) if faults.size else len(c["tick"])
    ramp = (c["flags"][:n] & FLAG_STOP_RAMP) != 0
    gaps = np.nonzero(np.diff(c["tick"][:n]) != 1)[0]
    if gaps.size and meta.get("velocity_source") == "difference":
        n = int(gaps[0]) + 1  # a skipped tick changes the difference quotient's time base
    r = rerun(log, ctrl, n, progress or (lambda k: None))
    got = r.out
    rows = np.arange(n)
    compared = [(name, rows, c) for name in CHECKED] if log.level == "full" else [("tau", rows, c)]
    if log.views is not None:
        at = np.searchsorted(c["tick"][:n], log.views["tick"])
        keep = (at < n) & (c["tick"][np.minimum(at, n - 1)] == log.views["tick"])
        sel = np.nonzero(keep)[0]
        view = {name: log.views[name][sel] for name in CHECKED}
        compared += [(name, at[sel], view, True) for name in CHECKED]
    first = None
    for entry in compared:
        name, idx, src = entry[:3]
        logged = np.ascontiguousarray(src[name][:len(idx)] if len(entry) > 3 else src[name][:n])
        mine = np.ascontiguousarray(got[name][idx])
        mismatch = np.any(mine.view(np.int64) != logged.view(np.int64), axis=1)
        if name == "tau":
            mismatch &= ~ramp[idx]
        differ = np.nonzero(mismatch)[0]
        if differ.size and (first is None or idx[differ[0]] < first[0]):
            first = (int(idx[differ[0]]), name, logged[differ[0]])
    tail = f" (stopped at tick {int(c['tick'][n])}: fault, zero commanded)" if n < len(c["tick"]) else ""
    if ramp.any():
        tail += f"; tau not compared on {int(ramp.sum())} stop-ramp ticks (scaled by the ramp)"
    if r.state_mismatch is not None and (first is None or r.state_mismatch[0] <= first[0]):
        k, why = r.state_mismatch
        return Verdict(False, f"MISMATCH at the start of tick {int(c['tick'][k])} (file boundary): {why}", warnings)
    if first is not None:
        k, name, logged = first
        j = int(np.nonzero(got[name][k].view(np.int64) != np.ascontiguousarray(logged).view(np.int64))[0][0])
        a, b = float(logged[j]), float(got[name][k][j])     # plain floats: repr is the shortest exact text
        return Verdict(False, f"MISMATCH at tick {int(c['tick'][k])} field {name}[{j}]: "
                       f"logged {a!r}, re-run {b!r}", warnings)
    if log.level == "full":
        what = "tau_cmd, tau, z2, z3 identical bit for bit"
    else:
        nv = 0 if log.views is None else len(log.views["tick"])
        what = (f"tau identical bit for bit, tau_cmd, z2, z3 too on {nv} full records, controller state on "
                f"{len(log.resumes)} file boundaries")
    return Verdict(True, f"{n} ticks re-run, {what}{tail}", warnings)


def logged_trace(log, meta: dict):
    """The per-tick arrays the figures want, from a log (τ̂_d = M(q) z3, τ_d = M(q) d_true)."""
    c = log.cycles
    _, model = logged_model(meta)
    n = len(c["tick"])
    tau_hat = np.empty_like(c["z3"])
    tau_true = np.full_like(c["z3"], np.nan)
    has_truth = bool(np.isfinite(c["d_true"]).any())
    for k in range(n):
        m = model.mass_matrix(c["q"][k])
        tau_hat[k] = m @ c["z3"][k]
        if has_truth:
            tau_true[k] = m @ c["d_true"][k]
    return SimpleNamespace(t=c["t"], e1=c["e1"], tau=c["tau"], tau_d_hat=tau_hat, flags=c["flags"],
                           tau_d_true=tau_true if has_truth else None)
