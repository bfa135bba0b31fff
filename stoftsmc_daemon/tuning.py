"""Multi-objective gain tuning of one law on Optuna: the study behind ``stoftsmc tune``.

Objectives (both minimised) over the cases run (default I–III, each its configured duration):
the mean MAE over joints and cases (deg) and the mean chatter of joints 1–3 (N·m RMS of
Δτ). Constraints (Optuna's ``constraints_func``, feasible when ≤ 0): the saturated-tick
fraction below 1 % on every joint and case; Theorem 1's spectral condition, radius of A
(eq. 13) < 1; and the law's linear closed loop stable at the controller's actuation delay
(``control/delay.py``). The search space is declared by the law's gain sections
(:mod:`stoftsmc_daemon.control.laws.search`): one scalar per gain (applied to every joint),
or one factor on the set's per-joint vector.

Fairness (the paper's rule): every law gets the same budget, the same trials of the same
cases, duration and seed. Storage: in-memory for one process; ``jobs`` > 1 without a storage
uses a SQLite file beside the output; any Optuna RDB URL (e.g. ``postgresql://host/db``) lets
processes on several machines join one study. The chosen trial: the lowest MAE on the Pareto
front with chatter at most ``max_chatter``, else the lowest chatter.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from stoftsmc_base.errors import InputError

from .config import CASES, load_config

# ----------------------------------------------------------------------------- search space

def trial_gain_set(trial, law, base):
    """A gain set for ``trial``: each of the law's gains searched as its gain section declares
    (:mod:`stoftsmc_daemon.control.laws.search`)."""
    from .control.laws import law_class
    from .control.laws.gains import gain_keys, required_keys
    from .control.laws.search import rule

    keys = gain_keys()
    h = trial.user_attrs_h
    sections = {}
    for key in required_keys(law_class(law)):   # an optional key (DEM's dem) is kept as it is
        cur = getattr(base, key)
        vals = {}
        for name, v in cur.model_dump().items():
            r = rule(keys[key], name)
            lo, hi = r.bounds(v, h)
            if r.kind == "scale":
                vals[name] = np.asarray(v, dtype=float) * trial.suggest_float(f"{key}.{name}.scale", lo, hi, log=r.log)
            else:
                x = trial.suggest_float(f"{key}.{name}", lo, hi, log=r.log)
                vals[name] = x if v is None or np.ndim(v) == 0 else np.full(np.shape(v), x)   # one number per joint
        sections[key] = keys[key](**vals)
    return base.replace(name="trial", **sections)


class Objective:
    """One trial: the constraints, then each case simulated; returns (MAE deg, chatter N·m)."""


    def __init__(self, cfg_path, law, gains, cases, duration):
        self.cfg_path, self.law, self.gains, self.cases, self.duration = cfg_path, law, gains, cases, duration
        self.cfg = None

    def __call__(self, trial):
        from stoftsmc_base.errors import RuntimeFault

        from .control import delay, theory
        from .control.metrics import run_metrics
        from .simulate import simulate

        if self.cfg is None:
            self.cfg = load_config(self.cfg_path)
        cfg = self.cfg
        trial.user_attrs_h = cfg.h
        gs = trial_gain_set(trial, self.law, cfg.gains(self.gains))
        # constraints first: an unstable candidate is not simulated
        theorem1 = 0.0
        if "sto" in gs.sections:
            theorem1 = max(theory.spectral_radius(theory.observer_error_matrix(l3, l4, cfg.h))
                           for l3, l4 in zip(gs.sto.L3, gs.sto.L4)) - 1.0
        d = int(cfg.controller.actuation_delay_ticks)
        inertia = np.ones(6)
        from .control.laws import law_class

        loop = law_class(self.law).linear
        radius = (delay.law_report(gs, loop, cfg.h, cfg.controller.relaxation, inertia, (d,))[d]["max"]
                  if loop is not None and d <= max(delay.DELAYS) else 0.0)
        stab = radius - (1.0 - delay.MARGINAL_TOL)
        sat, mae, chat = 0.0, [], []
        if theorem1 < 0 and stab < 0:
            c = cfg.with_gain_set(gs.replace(name="trial"))
            for case in self.cases:
                try:
                    r = simulate(c, case, law=self.law, gains="trial", duration=self.duration)
                    m = run_metrics(r.q_ref, r.q_true, r.e1, r.tau, r.saturated)
                except RuntimeFault:
                    m = {"mae_deg": [1e3] * 6, "chatter_nm": [1e3] * 6, "saturated_fraction": [1.0] * 6}
                mae.append(np.mean(m["mae_deg"]))
                chat.append(np.mean(m["chatter_nm"][:3]))
                sat = max(sat, max(m["saturated_fraction"]))
        else:
            mae, chat, sat = [1e3], [1e3], 1.0
        cons = (sat - 0.01, theorem1, stab)
        trial.set_user_attr("constraints", cons)
        if _NEW_CONSTRAINTS:   # optuna >= 5: per-trial constraints, read by the samplers
            for key, v in zip(("saturation", "theorem1", "delay"), cons):
                trial.set_constraint(key, float(v))
        trial.set_user_attr("saturated", sat)
        trial.set_user_attr("worker_pid", os.getpid())   # which process ran it (several share a study)
        trial.set_user_attr("delay_radius", radius)
        return float(np.mean(mae)), float(np.mean(chat))


def base_params(law, base, h: float) -> dict:
    """The starting set as trial parameters (the names of :func:`trial_gain_set`; a scale 1, a value at the
    set's largest, kept inside its search's bounds)."""
    from .control.laws import law_class
    from .control.laws.gains import gain_keys, required_keys
    from .control.laws.search import rule

    keys = gain_keys()
    out = {}
    for key in required_keys(law_class(law)):   # an optional key (DEM's dem) is kept as it is
        for name, v in getattr(base, key).model_dump().items():
            r = rule(keys[key], name)
            lo, hi = r.bounds(v, h)
            if r.kind == "scale":
                out[f"{key}.{name}.scale"] = 1.0
            else:
                start = hi if v is None else float(np.max(v))
                out[f"{key}.{name}"] = float(min(max(start, lo), hi))
    return out


def _constraints(trial):
    return trial.user_attrs["constraints"]


def _sampler(seed):
    import optuna

    global _NEW_CONSTRAINTS
    _NEW_CONSTRAINTS = hasattr(optuna.trial.Trial, "set_constraint")
    kw = {} if _NEW_CONSTRAINTS else {"constraints_func": _constraints}
    return optuna.samplers.TPESampler(seed=seed, multivariate=True, **kw)


_NEW_CONSTRAINTS = False


def worker(storage, study_name, objective, n_trials, seed):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = _sampler(seed)
    study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler)
    study.optimize(objective, n_trials=n_trials)


def tune_law(config: str, law: str, cfg, *, trials: int, jobs: int = 1, storage: str | None = None,
             study_name: str | None = None, gains: str | None = None, cases: str = ",".join(CASES),
             duration: float | None = None, seed: int = 0, out: str | Path = "tune-out",
             max_chatter: float = 15.0) -> dict:
    """Run (or continue) the study of ``law`` on the config file ``config`` (``cfg`` loaded from it):
    ``trials`` trials over ``jobs`` worker processes; the Pareto front as ``out/pareto-<law>.png``.
    Returns the counts, the front, the chosen trial (or None), wall time, figure, study and storage."""
    import multiprocessing

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if storage is None and jobs > 1:
        storage = f"sqlite:///{(out / 'tune.db').resolve()}"
    name = study_name or f"tune-{law}"
    case_list = [c.strip() for c in cases.split(",") if c.strip()]
    for c in case_list:
        if c not in CASES:
            raise InputError(f"--cases: expected cases of {', '.join(CASES)}, got {c!r}")
    objective = Objective(config, law, gains, case_list, duration)
    sampler = _sampler(seed)
    study = optuna.create_study(study_name=name, storage=storage, directions=["minimize", "minimize"],
                                sampler=sampler, load_if_exists=True)
    if not study.trials:
        # the starting set is trial 0, so the front is never worse than what the config has
        study.enqueue_trial(base_params(law, cfg.gains(gains), cfg.h), skip_if_exists=True)
    t0 = time.monotonic()
    if jobs <= 1:
        study.optimize(objective, n_trials=trials)
    else:
        n = trials
        if any(t.state == optuna.trial.TrialState.WAITING for t in study.trials):
            # The enqueued starting set runs here: two workers popping it from the shared storage at
            # once both ran it (one constraint set twice, one trial short of --trials).
            study.optimize(objective, n_trials=1)
            n -= 1
        share = [n // jobs + (1 if i < n % jobs else 0) for i in range(jobs)]
        ctx = multiprocessing.get_context("spawn")
        procs = [ctx.Process(target=worker, args=(storage, name, objective, n, seed + 1 + i))
                 for i, n in enumerate(share) if n]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        bad = [p.exitcode for p in procs if p.exitcode]
        if bad:
            raise InputError(f"tune: {len(bad)} worker process(es) failed (exit {bad[0]})")
        study = optuna.load_study(study_name=name, storage=storage)
    wall = time.monotonic() - t0
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    feasible = [t for t in done if all(c <= 0 for c in t.user_attrs["constraints"])]
    front = [t for t in study.best_trials if all(c <= 0 for c in t.user_attrs["constraints"])]
    chosen = None
    if front:
        below = [t for t in front if t.values[1] <= max_chatter]
        chosen = min(below, key=lambda t: t.values[0]) if below else min(front, key=lambda t: t.values[1])
    fig = _pareto_figure(done, front, chosen, out / f"pareto-{law}.png", law)
    return {"law": law, "trials": len(done), "feasible": len(feasible), "front": front, "chosen": chosen,
            "wall_s": wall, "figure": fig, "study": name, "storage": storage or "in-memory"}


def _pareto_figure(done, front, chosen, path, law):
    from .plots import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ok = [t for t in done if all(c <= 0 for c in t.user_attrs["constraints"])]
    bad = [t for t in done if t not in ok and t.values[0] < 1e3]
    if bad:
        ax.scatter([t.values[1] for t in bad], [t.values[0] for t in bad], marker="x", c="tab:red", s=14,
                   label="infeasible (saturation)")
    ax.scatter([t.values[1] for t in ok], [t.values[0] for t in ok], c="0.6", s=12, label="feasible")
    if front:
        f = sorted(front, key=lambda t: t.values[1])
        ax.plot([t.values[1] for t in f], [t.values[0] for t in f], "o-", c="tab:blue", ms=4, label="Pareto front")
    if chosen is not None:
        ax.scatter([chosen.values[1]], [chosen.values[0]], marker="*", s=160, c="tab:orange", label="written", zorder=5)
    ax.set_xlabel("chatter, joints 1-3 (N·m RMS of Δτ)")
    ax.set_ylabel("MAE, mean over joints and cases (deg)")
    ax.set_yscale("log")
    ax.set_title(f"stoftsmc tune: {law}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def chosen_gain_set(trial, law: str, base, h: float):
    """The gain set a finished ``trial`` (its parameters) stands for, built from ``base``."""
    return trial_gain_set(_Fixed(trial.params, h), law, base)


class _Fixed:
    """A trial stand-in that replays chosen parameters through :func:`trial_gain_set`."""

    def __init__(self, params, h):
        self.params, self.user_attrs_h = params, h

    def suggest_float(self, name, *a, **kw):
        return self.params[name]
