"""``stoftsmc replay FILE...``: Table 2 metrics and figures from a log; ``--check``
re-runs the logged controller on the logged inputs and verifies it bit for bit.

The re-run builds the controller from the logged ``/stoftsmc/config`` (law, gain
set, velocity source, relaxation, h, torque limits, initial observer state),
feeds it the logged ``q``, ``v`` and references tick by tick, and compares
``tau_cmd``, ``tau``, ``z2`` and ``z3`` with the log by their bit patterns.
Bitwise agreement is expected because the run and the replay execute the same
compiled kernels and pinocchio calls on the same float64 inputs; JSON/CDR
round-trip float64 exactly.
"""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np

from stoftsmc_base.errors import ConfigError, LogFormatError

from ..config import parse_config
from ..control.controller import Controller
from ..control.laws import LAWS
from ..control.metrics import markdown_table, run_metrics
from ..log.schema import FLAG_FAULT, FLAG_STOP_RAMP, SATURATION_MASK
from ..model import RobotModel, file_sha256
from .common import results_json, write_json

CHECKED = ("tau_cmd", "tau", "z2", "z3")


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="an MCAP log, or every file of a rotated series")
    parser.add_argument("--check", action="store_true",
                        help="re-run the logged controller on the logged inputs; exit 1 at the first tick and field that differ")
    parser.add_argument("--json", metavar="OUT", help="write the metrics as JSON (same shape as compare)")
    parser.add_argument("--plots", metavar="DIR", help="write the figures of compare --plots for this run")


def run(args) -> int:
    from ..log import read_log

    log = read_log(args.files)
    meta = log.config
    for key in ("law", "gains", "h", "config"):
        if key not in meta:
            raise LogFormatError(f"{log.files[0]}: /stoftsmc/config has no {key!r}; not a stoftsmc run log")
    c = log.cycles
    n_ticks = len(c["tick"])
    if n_ticks == 0:
        raise LogFormatError(f"{log.files[0]}: the log holds no /stoftsmc/cycle messages")
    law, h = meta["law"], meta["h"]
    if args.plots and not log.derived:  # a compact log: the figures want z3, rebuilt by re-running the law
        from ..log.derive import complete

        complete(log, _controller(meta))
    metrics = run_metrics(c["q_ref"], c["q_true"], c["e1"], c["tau"], c["flags"] & SATURATION_MASK)
    print(f"{len(log.files)} file(s), {n_ticks} ticks ({n_ticks * h:g} s at h = {h:g} s), {law}, "
          f"gains {meta['gains']}, case {meta.get('case')}, source {meta.get('source', '?')}")
    print(markdown_table({law: metrics}))
    write_json(args.json, results_json(meta.get("case"), h, n_ticks * h, {law: metrics}))
    if args.plots:
        from ..plots import write_figures

        for path in write_figures({law: _trace(log, meta)}, args.plots, meta.get("case") or "run"):
            print(f"figure: {path}")
    if args.check:
        return check(log, meta)
    return 0


# Keys older logs carry that this build's schema no longer has, with what replaced them. Each
# describes only the simulated plant (what it measured, not what the law computed), so the re-run
# of the logged records does not depend on it; it is dropped before the config is parsed.
RETIRED_KEYS = {("plant", "position_sensor"): "bus.cia402.feedback"}


def _current_keys(config: dict) -> dict:
    """``config`` without :data:`RETIRED_KEYS` (a copy where one was present)."""
    out = config
    for (section, key) in RETIRED_KEYS:
        if isinstance(out.get(section), dict) and key in out[section]:
            out = {**out, section: {k: v for k, v in out[section].items() if k != key}}
    return out


def logged_model(meta: dict):
    """The logged config and the robot model it names (the logged URDF path first)."""
    try:
        cfg = parse_config(_current_keys(meta["config"]), "/stoftsmc/config")
    except ConfigError as exc:
        raise LogFormatError(f"logged config does not load: {exc}") from None
    return cfg, RobotModel.of_robot(cfg.robot, meta.get("urdf_path") or cfg.robot.urdf)


def _controller(meta: dict) -> Controller:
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


def check(log, meta: dict) -> int:
    """Re-run and compare; print the verdict; 0 if every checked tick matches bit for bit, else 1.

    A compact log holds tau on every tick, the full record on its view ticks and the
    controller state at each file start: all three are compared.
    """
    from ..log.derive import rerun
    from ..log.runconfig import version_differences

    c = log.cycles
    ctrl = _controller(meta)
    if differ := version_differences(meta.get("versions")):
        # a warning, not a failure: the comparison below decides; a difference explains a mismatch
        print(f"replay --check: warning: logged with other versions: {'; '.join(differ)}", file=sys.stderr)
    # A fault tick's record holds the zero actually commanded, not the law's output: stop there.
    # Stale feedback and overruns change nothing for the law (it ran on the logged inputs);
    # stop-ramp ticks log the law's tau_cmd and a scaled tau, so tau is not compared there.
    faults = np.nonzero(c["flags"] & FLAG_FAULT)[0]
    n = int(faults[0]) if faults.size else len(c["tick"])
    ramp = (c["flags"][:n] & FLAG_STOP_RAMP) != 0
    gaps = np.nonzero(np.diff(c["tick"][:n]) != 1)[0]
    if gaps.size and meta.get("velocity_source") == "difference":
        n = int(gaps[0]) + 1  # a skipped tick changes the difference quotient's time base
    progress = _Progress(n)
    r = rerun(log, ctrl, n, progress.update)
    progress.done()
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
        print(f"replay --check: MISMATCH at the start of tick {int(c['tick'][k])} (file boundary): {why}",
              file=sys.stderr)
        return 1
    if first is not None:
        k, name, logged = first
        j = int(np.nonzero(got[name][k].view(np.int64) != np.ascontiguousarray(logged).view(np.int64))[0][0])
        a, b = float(logged[j]), float(got[name][k][j])     # plain floats: repr is the shortest exact text
        print(f"replay --check: MISMATCH at tick {int(c['tick'][k])} field {name}[{j}]: "
              f"logged {a!r}, re-run {b!r}", file=sys.stderr)
        return 1
    if log.level == "full":
        what = "tau_cmd, tau, z2, z3 identical bit for bit"
    else:
        nv = 0 if log.views is None else len(log.views["tick"])
        what = (f"tau identical bit for bit, tau_cmd, z2, z3 too on {nv} full records, controller state on "
                f"{len(log.resumes)} file boundaries")
    print(f"replay --check: {n} ticks re-run, {what}{tail}")
    return 0


class _Progress:
    """A one-line progress bar on a terminal for long logs; silent otherwise."""

    def __init__(self, total: int):
        self.total = total
        self.on = total > 20000 and sys.stderr.isatty()
        self.step = max(1, total // 50)

    def update(self, k: int) -> None:
        if self.on and k % self.step == 0:
            done = k * 50 // self.total
            sys.stderr.write(f"\rreplay [{'#' * done}{'.' * (50 - done)}] {k}/{self.total}")
            sys.stderr.flush()

    def done(self) -> None:
        if self.on:
            sys.stderr.write("\r" + " " * 80 + "\r")


def _trace(log, meta: dict):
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
