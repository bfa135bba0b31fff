"""``stoftsmc tune``: multi-objective gain tuning of one law (or every compared law) on Optuna.

Objectives (both minimised) over the cases run (default I–III, each its configured duration):
the mean MAE over joints and cases (deg) and the mean chatter of joints 1–3 (N·m RMS of
Δτ). Constraints (Optuna's ``constraints_func``, feasible when ≤ 0): the saturated-tick
fraction below 1 % on every joint and case; Theorem 1's spectral condition, radius of A
(eq. 13) < 1; and the law's linear closed loop stable at the controller's actuation delay
(``control/delay.py``). The search space is one scalar per gain (applied to every joint)
for the keys the law reads (``Law.Gains``), log-uniform over a decade or two around the
config's set; PD and computed torque scale the set's per-joint vectors.

Fairness (the paper's rule): every law gets the same budget, ``--trials`` trials of the same
cases, duration and seed. Storage: in-memory for one process; ``--jobs N`` > 1 without
``--storage`` uses a SQLite file beside the output; ``--storage URL`` (any Optuna RDB URL,
e.g. ``postgresql://host/db``) lets processes on several machines join one study (run the
same command on each). The chosen trial (lowest MAE on the Pareto front with chatter at
most ``--max-chatter``, else the lowest chatter) is written as a new gain set into the YAML
(``--write``; comments kept, the block appended under ``gains:``) and the Pareto front as a PNG.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from stoftsmc_base.errors import InputError

from ..config import CASES, load_config

OPTUNA_MISSING = "tune: needs optuna (pip install 'stoftsmc[tune]')"


def add_arguments(parser) -> None:
    from ..control.laws import LAWS

    parser.add_argument("--config", metavar="F", required=True, help="YAML configuration (file or shipped name)")
    parser.add_argument("--law", metavar="LAW", required=True, choices=(*LAWS, "all"),
                        help=f"law to tune: {', '.join(LAWS)}, or all (the compared laws, same budget each)")
    parser.add_argument("--trials", type=int, required=True, metavar="N", help="trials per law (the budget)")
    parser.add_argument("--storage", metavar="URL", help="Optuna storage URL (sqlite:///f.db, postgresql://...)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N", help="worker processes on this machine")
    parser.add_argument("--study", metavar="NAME", help="study name (default: tune-<law>)")
    parser.add_argument("--gains", metavar="NAME", help="gain set to start from (default: controller.gains)")
    parser.add_argument("--name", metavar="SET", help="name of the gain set written (default: tuned-<law>)")
    parser.add_argument("--cases", default=",".join(CASES), metavar="I,II,III", help="cases per trial")
    parser.add_argument("--duration", type=float, metavar="S", help="simulated seconds per case (default: the case's)")
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="sampler seed (default %(default)s)")
    parser.add_argument("--max-chatter", type=float, default=15.0, metavar="NM",
                        help="chatter (joints 1-3) the written set must stay below, if any trial does (default %(default)g)")
    parser.add_argument("--out", metavar="DIR", default="tune-out", help="folder of the Pareto PNG and SQLite file")
    parser.add_argument("--write", action="store_true", help="write the chosen gain set into the config file")


# ----------------------------------------------------------------------------- search space

def _space(trial, law, base):
    """A gain set for ``trial``: each of the law's gains searched as its gain section declares
    (:mod:`stoftsmc_daemon.control.laws.search`)."""
    from ..control.laws import law_class
    from ..control.laws.gains import gain_keys
    from ..control.laws.search import rule

    keys = gain_keys()
    h = trial.user_attrs_h
    sections = {}
    for key in law_class(law).Gains.model_fields:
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


class _Objective:
    def __init__(self, cfg_path, law, gains, cases, duration):
        self.cfg_path, self.law, self.gains, self.cases, self.duration = cfg_path, law, gains, cases, duration
        self.cfg = None

    def __call__(self, trial):
        from stoftsmc_base.errors import RuntimeFault

        from ..control import delay, theory
        from ..control.metrics import run_metrics
        from ..simulate import simulate

        if self.cfg is None:
            self.cfg = load_config(self.cfg_path)
        cfg = self.cfg
        trial.user_attrs_h = cfg.h
        gs = _space(trial, self.law, cfg.gains(self.gains))
        # constraints first: an unstable candidate is not simulated
        theorem1 = 0.0
        if "sto" in gs.sections:
            theorem1 = max(theory.spectral_radius(theory.observer_error_matrix(l3, l4, cfg.h))
                           for l3, l4 in zip(gs.sto.L3, gs.sto.L4)) - 1.0
        d = int(cfg.controller.actuation_delay_ticks)
        inertia = np.ones(6)
        from ..control.laws import law_class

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
    """The starting set as trial parameters (the names of :func:`_space`; a scale 1, a value at the
    set's largest, kept inside its search's bounds)."""
    from ..control.laws import law_class
    from ..control.laws.gains import gain_keys
    from ..control.laws.search import rule

    keys = gain_keys()
    out = {}
    for key in law_class(law).Gains.model_fields:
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


def _worker(storage, study_name, objective, n_trials, seed):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = _sampler(seed)
    study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler)
    study.optimize(objective, n_trials=n_trials)


def tune_law(args, law, cfg) -> dict:
    import multiprocessing

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    storage = args.storage
    if storage is None and args.jobs > 1:
        storage = f"sqlite:///{(out / 'tune.db').resolve()}"
    name = args.study or f"tune-{law}"
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            raise InputError(f"--cases: expected cases of {', '.join(CASES)}, got {c!r}")
    objective = _Objective(args.config, law, args.gains, cases, args.duration)
    sampler = _sampler(args.seed)
    study = optuna.create_study(study_name=name, storage=storage, directions=["minimize", "minimize"],
                                sampler=sampler, load_if_exists=True)
    if not study.trials:
        # the starting set is trial 0, so the front is never worse than what the config has
        study.enqueue_trial(base_params(law, cfg.gains(args.gains), cfg.h), skip_if_exists=True)
    t0 = time.monotonic()
    if args.jobs <= 1:
        study.optimize(objective, n_trials=args.trials)
    else:
        n = args.trials
        if any(t.state == optuna.trial.TrialState.WAITING for t in study.trials):
            # The enqueued starting set runs here: two workers popping it from the shared storage at
            # once both ran it (one constraint set twice, one trial short of --trials).
            study.optimize(objective, n_trials=1)
            n -= 1
        share = [n // args.jobs + (1 if i < n % args.jobs else 0) for i in range(args.jobs)]
        ctx = multiprocessing.get_context("spawn")
        procs = [ctx.Process(target=_worker, args=(storage, name, objective, n, args.seed + 1 + i))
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
        below = [t for t in front if t.values[1] <= args.max_chatter]
        chosen = min(below, key=lambda t: t.values[0]) if below else min(front, key=lambda t: t.values[1])
    fig = _pareto_figure(done, front, chosen, out / f"pareto-{law}.png", law)
    return {"law": law, "trials": len(done), "feasible": len(feasible), "front": front, "chosen": chosen,
            "wall_s": wall, "figure": fig, "study": name, "storage": storage or "in-memory"}


def _pareto_figure(done, front, chosen, path, law):
    from ..plots import _pyplot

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


# ----------------------------------------------------------------------------- YAML


def gain_set_yaml(name: str, gs, comment: str) -> str:
    lines = [f"  {name}:{' ' * max(1, 25 - len(name))}# {comment}"]
    for key, sec in gs.sections.items():
        items = []
        for k, v in sec.model_dump().items():
            arr = np.atleast_1d(np.asarray(v, dtype=float))
            val = f"{float(arr[0]):.6g}" if np.all(arr == arr[0]) else "[" + ", ".join(f"{x:.6g}" for x in arr) + "]"
            items.append(f"{k}: {val}")
        lines.append(f"    {key}: {{{', '.join(items)}}}")
    return "\n".join(lines) + "\n"


def write_gain_set(path: Path, name: str, block: str) -> None:
    """Put ``block`` under the top-level ``gains:`` (replacing a set of that name), keeping every comment."""
    text = path.read_text().splitlines(keepends=True)
    try:
        g = next(i for i, line in enumerate(text) if line.rstrip().startswith("gains:") and not line.startswith(" "))
    except StopIteration:
        raise InputError(f"{path}: no top-level gains: section to write into") from None
    end = next((i for i in range(g + 1, len(text)) if text[i].strip() and not text[i].startswith((" ", "#"))),
               len(text))
    start = next((i for i in range(g + 1, end) if text[i].startswith(f"  {name}:")), None)
    if start is not None:
        stop = next((i for i in range(start + 1, end) if text[i].startswith("  ") and not text[i].startswith("   ")
                     and text[i].strip() and not text[i].lstrip().startswith("#")), end)
        text[start:stop] = [block]
    else:
        while end > g + 1 and not text[end - 1].strip():
            end -= 1
        text[end:end] = [block]
    path.write_text("".join(text))


def run(args) -> int:
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise InputError(OPTUNA_MISSING) from None
    if args.trials < 1 or args.jobs < 1:
        raise InputError(f"--trials/--jobs: expected positive numbers, got {args.trials}/{args.jobs}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration: expected a positive number of seconds, got {args.duration!r}")
    cfg = load_config(args.config)
    cfg.gains(args.gains)
    from ..control.laws import compared_laws

    laws = compared_laws() if args.law == "all" else (args.law,)
    for law in laws:
        r = tune_law(args, law, cfg)
        print(f"{law}: {r['trials']} trials ({r['feasible']} feasible) in {r['wall_s']:.1f} s wall, "
              f"storage {r['storage']}, study {r['study']}; Pareto front {len(r['front'])} trial(s); "
              f"figure {r['figure']}")
        if r["chosen"] is None:
            print(f"  {law}: no feasible trial; nothing written")
            continue
        t = r["chosen"]
        print(f"  chosen trial {t.number}: MAE {t.values[0]:.4g} deg, chatter {t.values[1]:.4g} N·m, "
              f"saturated {t.user_attrs['saturated']:.4f}, delay radius {t.user_attrs['delay_radius']:.4f}")
        obj = _Objective(args.config, law, args.gains, [], None)
        obj.cfg = cfg
        gs = _space(_Fixed(t.params, cfg.h), law, cfg.gains(args.gains))
        name = args.name or f"tuned-{law}"
        block = gain_set_yaml(name, gs, f"stoftsmc tune --law {law} --trials {args.trials}: trial {t.number}, "
                                        f"MAE {t.values[0]:.3g} deg, chatter {t.values[1]:.3g} N·m")
        print(block, end="")
        if args.write:
            if not Path(args.config).is_file():
                raise InputError(f"--write: {args.config} is not a file (give the YAML's path)")
            write_gain_set(Path(args.config), name, block)
            load_config(args.config)          # the file must still load
            print(f"  wrote gain set {name!r} into {args.config}")
    return 0


class _Fixed:
    """A trial stand-in that replays chosen parameters through :func:`_space`."""

    def __init__(self, params, h):
        self.params, self.user_attrs_h = params, h

    def suggest_float(self, name, *a, **kw):
        return self.params[name]
