"""``stoftsmc order``: order of accuracy of the ultimate tracking-error bound in h.

Theorem 2 (eq. 29–31) predicts ``|e1(∞)| = O(h³)`` for the STO-FTSMC with
α = 2/3 and eq. 35 ``O(h²)`` for the STO-LSMC. This verb measures it:

* the same gains (``--gains``, default the config's) are run at
  h = 0.25, 0.5, 1, 2 ms (``--steps``) via ``cfg.with_h(h)``; the paper's
  condition 0 < h·c1 < 1 is checked at the largest h, and Theorem 1's spectral
  condition (radius of A, eq. 13, below 1) at every h (an InputError if not:
  L3 and L4 are per-tick gains, so a set valid at 1 ms can diverge at 2 ms);
* with **ideal measurement**: the order is a property of the discretization,
  not of the sensor, so the plant is built with ``encoder_counts_per_rev = 0``
  (no quantization), ``position_noise = 0`` and ``velocity_noise = 0``
  (a copy of ``cfg.plant``), on the rigid ``ideal`` plant profile without actuation delay
  (eq. 5's plant); everything else of the plant
  (20 % mass/inertia error, friction) stays, so the disturbance d of eq. 5 is
  the model error and its rate of change is O(h) per tick as Remark 1 assumes;
* under both plant integrators (``continuous``: substeps with ZOH torque;
  ``discrete``: eq. 5 exactly);
* ultimate error bound, per run::

      E(h) = max over joints i, max over ticks k with k·h ≥ T/2, of |e1_i(k)|   [rad]

  on the case's reference (default Case I, T = ``--duration``, default 4 s),
  i.e. the largest error over the second half of the run, after the start-up
  transient has died out;
* slope p = least-squares fit of log E against log h (E ≈ c·h^p), reported
  beside the theory's 3 (FTSMC) and 2 (LSMC): the laws of the table that declare
  ``Law.error_order``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stoftsmc_base.errors import InputError

from ..control.laws import LAWS as LAW_TABLE
from .common import add_config, read_config, write_json

#: the laws whose bound's order the paper proves (Law.error_order), and that order
THEORY = {name: float(law.error_order) for name, law in LAW_TABLE.items() if law.error_order is not None}
LAWS = tuple(THEORY)
INTEGRATORS = ("continuous", "discrete")
DEFAULT_STEPS_MS = (0.25, 0.5, 1.0, 2.0)


def add_arguments(parser) -> None:
    add_config(parser)
    parser.add_argument("--json", metavar="OUT", help="write bounds and slopes as JSON")
    parser.add_argument("--plot", metavar="PNG", help="write a log-log plot of the bound against h")
    parser.add_argument("--gains", metavar="NAME", help="gain set from the config (default: controller.gains)")
    parser.add_argument("--case", choices=("I", "II", "III"), default="I",
                        help="case whose reference and loads are used (default %(default)s)")
    parser.add_argument("--duration", type=float, default=4.0, metavar="S",
                        help="simulated seconds per run; the bound is taken over the second half (default %(default)g)")
    parser.add_argument("--steps", metavar="MS,MS,...", default=",".join(f"{x:g}" for x in DEFAULT_STEPS_MS),
                        help="sampling periods in ms, comma-separated (default %(default)s)")


def parse_steps(text: str) -> list[float]:
    """``"0.25,0.5,1,2"`` (ms) → sorted periods in s; at least two distinct positive values."""
    try:
        ms = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InputError(f"--steps: expected comma-separated numbers of ms, got {text!r}") from None
    if len(set(ms)) < 2 or any(not (math.isfinite(x) and x > 0) for x in ms):
        raise InputError(f"--steps: expected at least two distinct positive periods in ms, got {text!r}")
    return sorted(x * 1e-3 for x in set(ms))


def ideal_measurement(cfg):
    """The config with a perfect sensor: no encoder quantization, no position or velocity noise."""
    plant = cfg.plant.model_copy(update=dict(profile="ideal", actuation_delay_ticks=0, encoder_counts_per_rev=0,
                                             position_noise=0.0, velocity_noise=0.0))
    return dataclasses.replace(cfg, plant=plant)


def ultimate_bound(e1: np.ndarray) -> float:
    """``max_i max_{k ≥ N/2} |e1_i(k)|`` (rad): the second half of the run."""
    tail = np.abs(e1[len(e1) // 2:])
    return float(tail.max())


def fit_slope(hs, bounds) -> float:
    """Least-squares slope of log(bound) against log(h)."""
    x, y = np.log(np.asarray(hs)), np.log(np.asarray(bounds))
    return float(np.polyfit(x, y, 1)[0])


def run(args) -> int:
    from ..simulate import simulate

    cfg = read_config(args)
    steps = parse_steps(args.steps)
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration: expected a positive number of seconds, got {args.duration!r}")
    gs = cfg.gains(args.gains)
    h_max = steps[-1]
    keys = dict.fromkeys(key for law in LAWS for key in LAW_TABLE[law].Gains.model_fields)   # in order, once
    surfaces = [(f"{key}.C1", gs.sections[key].C1) for key in keys if hasattr(gs.sections.get(key), "C1")]
    for name, c1 in surfaces:
        if np.any(h_max * c1 >= 1.0):
            raise InputError(f"gains.{gs.name}.{name}: needs 0 < h*C1 < 1 at the largest h = {h_max * 1e3:g} ms, "
                             f"i.e. C1 < {1 / h_max:g}; got max C1 = {float(np.max(c1)):g}")
    for h in steps:
        # Theorem 1's spectral condition: L3, L4 are per-tick gains, so A of eq. 13 changes with h
        radius = max(float(max(abs(np.linalg.eigvals(np.array([[1.0 - l3, h], [-l4, 1.0]])))))
                     for l3, l4 in zip(*np.broadcast_arrays(np.atleast_1d(gs.sto.L3), np.atleast_1d(gs.sto.L4))))
        if radius >= 1.0:
            raise InputError(f"gains.{gs.name}.sto: the observer error matrix A (eq. 13) has spectral radius "
                             f"{radius:.3f} >= 1 at h = {h * 1e3:g} ms (Theorem 1 needs < 1); "
                             f"lower L4 or the largest --steps")
        if int(round(args.duration / h)) < 4:
            raise InputError(f"--duration {args.duration:g} s is too short for h = {h * 1e3:g} ms")
    ideal = ideal_measurement(cfg)
    print(f"order of accuracy: gains {gs.name}, case {args.case} reference, {args.duration:g} s per run; "
          f"IDEAL measurement (encoder_counts_per_rev 0, position/velocity noise 0; plant model error and friction kept)")
    print("E(h) = max over joints and over the second half of the run of |e1| (rad); slope = LS fit of log E vs log h")
    results: dict[str, dict] = {}
    for integrator in INTEGRATORS:
        results[integrator] = {}
        for law in LAWS:
            bounds = []
            for h in steps:
                res = simulate(ideal.with_h(h), args.case, law=law, gains=gs.name, duration=args.duration,
                               integrator=integrator)
                bounds.append(ultimate_bound(res.e1))
            if not all(b > 0 and math.isfinite(b) for b in bounds):
                slope = float("nan")
            else:
                slope = fit_slope(steps, bounds)
            results[integrator][law] = {"h_s": steps, "bound_rad": bounds, "slope": slope, "theory": THEORY[law]}
            cells = "  ".join(f"h={h * 1e3:g}ms: {b:.3e}" for h, b in zip(steps, bounds))
            print(f"  {integrator:10s} {law:9s} {cells}  slope {slope:.2f} (theory {THEORY[law]:g})", flush=True)
    print()
    print("| integrator | law | measured slope | theory |")
    print("|---|---|---:|---:|")
    for integrator, laws in results.items():
        for law, r in laws.items():
            print(f"| {integrator} | {law} | {r['slope']:.2f} | {r['theory']:g} |")
    out = {
        "gains": gs.name, "case": args.case, "duration": args.duration,
        "measurement": "ideal (encoder_counts_per_rev 0, position_noise 0, velocity_noise 0)",
        "bound_definition": "max over joints and over ticks with k*h >= duration/2 of |e1| (rad)",
        "slope_definition": "least-squares slope of log(bound) vs log(h)",
        "results": results,
    }
    write_json(args.json, out)
    if args.plot:
        write_plot(args.plot, results)
        print(f"figure: {args.plot}")
    return 0


def write_plot(path: str, results: dict) -> None:
    from ..extras import need

    matplotlib = need("matplotlib", "--plot")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    styles = {"continuous": "-", "discrete": "--"}
    for integrator, laws in results.items():
        for law, r in laws.items():
            h = np.asarray(r["h_s"]) * 1e3
            ax.loglog(h, r["bound_rad"], styles[integrator], marker="o",
                      label=f"{law}, {integrator}: slope {r['slope']:.2f} (theory {r['theory']:g})")
    ax.set_xlabel("h (ms)")
    ax.set_ylabel("ultimate bound max|e1| (rad)")
    ax.set_title("Order of accuracy (ideal measurement)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise InputError(f"--plot {path}: cannot write ({exc.strerror})") from None
    finally:
        plt.close(fig)
