"""``stoftsmc check-config F`` (or ``--config F``): validate a config; print the gain theory
and the bus budget. ``--schema`` prints the config's JSON Schema instead (for editors).

Validation is :func:`~stoftsmc_daemon.config.load_config` (every problem is a
one-line :class:`~stoftsmc_base.errors.ConfigError`, exit 2) plus the CAN bus
budget (worst-case load over 100 % is a ConfigError too) and ``realtime.helper_priority``
below ``--rt-priority`` (as ``run`` checks it). The theory sections are
*reports*: a failed condition is printed as FAIL but the exit code stays 0, because
the paper's sufficient conditions are conservative and a config can be usable
without them (see :mod:`stoftsmc_daemon.control.theory`).

JSON (``--json OUT``), stable top-level keys: ``"h"`` (s), ``"channels"`` (from the
bus budget, ``{}`` without a bus section), ``"gains"`` (theory per gain set),
``"bus"`` (the full bus-budget dict or null), ``"bus_warnings"``, ``"bus_status"``,
``"config"``, ``"d1"``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from stoftsmc_base.errors import ConfigError, InputError

from ..config import Config, load_config
from ..control import theory
from ..extras import MissingExtra
from ..loop import RT_PRIORITY, check_helper_priority

_DESCRIPTION = """\
Validate a stoftsmc YAML config (exit 2 with a one-line message naming the key on
any error) and print, per gain set: the surface conditions 0 < h*c1i < 1 and alpha
(eq. 21, 30, 33); Theorem 1's spectral condition on A of eq. 13 and a searched
solution of inequality (14); the predicted bounds eta1 (Theorem 1), Lemma 1's
Phi(alpha) (eq. 10), the FTSMC bound rho1 (eq. 29) and the LSMC bound (eq. 35);
and the CAN bus budget. Theory conditions that fail are reported as FAIL but do not
change the exit code (0 = the config is valid)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = _DESCRIPTION
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.add_argument("config", metavar="F", nargs="?", default=None,
                        help="YAML config file, e.g. config/ur5.yaml, or a shipped config's name (ur5, demo)")
    parser.add_argument("--config", dest="config_opt", metavar="F", default=None,
                        help="the same as the positional F, like every other verb")
    parser.add_argument("--schema", action="store_true",
                        help="print the JSON Schema of a config file (for editors) and exit")
    parser.add_argument("--json", metavar="OUT", default=None,
                        help="also write the results as JSON to OUT (keys: h, channels, gains, bus, ...)")
    parser.add_argument("--gains", metavar="NAME", default=None,
                        help="gain set to analyse: a name under gains:, or 'all' "
                             "(default: the config's controller.gains)")
    parser.add_argument("--d1", metavar="D1", type=float, default=theory.DEFAULT_D1,
                        help="d1*, the bound on ||d'|| of Assumption 1, in rad/s^3; Theorem 1 uses "
                             f"beta = h*d1* (default: {theory.DEFAULT_D1:g})")
    parser.add_argument("--rt-priority", type=int, default=RT_PRIORITY, metavar="P",
                        help="the loop's SCHED_FIFO priority that run will get (default %(default)s, run's): "
                             "realtime.helper_priority must be below it")


# --------------------------------------------------------------------------- helpers


def _joint_range(cfg: Config) -> tuple[np.ndarray, str]:
    """Per-joint travel (rad) used to call a position bound vacuous, and where it came from.

    Soft limits when configured; otherwise the URDF's revolute limits read as XML (no
    pinocchio model is built); otherwise one full turn, 2π, as a stated assumption.
    """
    r = cfg.robot
    if r.soft_lower is not None and r.soft_upper is not None:
        return np.asarray(r.soft_upper) - np.asarray(r.soft_lower), "robot.soft_lower/upper"
    try:
        import xml.etree.ElementTree as ET

        from ..model import resolve_urdf

        path = resolve_urdf(r.urdf)
        spans = []
        for j in ET.parse(path).getroot().iter("joint"):
            if j.get("type") in ("revolute", "continuous"):
                lim = j.find("limit")
                if j.get("type") == "continuous" or lim is None or lim.get("lower") is None:
                    spans.append(2.0 * math.pi)
                else:
                    spans.append(float(lim.get("upper")) - float(lim.get("lower")))
        if len(spans) == len(r.initial_position):
            return np.array(spans), f"URDF limits ({path.name})"
    except Exception:
        pass
    return np.full(len(r.initial_position), 2.0 * math.pi), "assumed 2*pi (URDF limits not readable)"


def _row(label: str, values, fmt: str = "{:>11.4g}", unit: str = "") -> str:
    cells = "".join(fmt.format(v) if v is not None and not (isinstance(v, float) and math.isnan(v))
                    else f"{'-':>11}" for v in values)
    return f"    {label:<30}{cells}  {unit}".rstrip()


def _ok(flag: bool) -> str:
    return "ok" if flag else "FAIL"


def _fmt_result_line(r: dict) -> list[str]:
    if not r["found"]:
        return [f"      none found in the search box: {r['note']}"]
    lines = [
        f"      rho = {r['rho']:.4g}  (admissible: 0 < rho < {r['rho_max']:.4g}; picked to minimise eta1)",
        f"      P = P^T > 0, eigenvalues in [{r['P_eig_min']:.4g}, {r['P_eig_max']:.4g}]"
        f"  (condition number {r['P_eig_max'] / r['P_eig_min']:.3g})",
        f"      Lambda1 = {r['Lambda1']:.4g} I   Lambda2 = {r['Lambda2']:.4g} I   "
        f"Lambda3 = {r['Lambda3']:.4g} I   Q = {r['Q']:.4g} I",
        f"      max eigenvalue of (14)'s left side = {r['ineq14_max_eig']:.3g}  (<= 0: ok)",
    ]
    if r.get("P") is not None:
        P = r["P"]
        lines.insert(2, f"      P = [[{P[0][0]:.5g}, {P[0][1]:.5g}], [{P[1][0]:.5g}, {P[1][1]:.5g}]]")
    return lines


# --------------------------------------------------------------------------- sections


def _print_gain_set(res: dict, out) -> None:
    n = len(res["hC1_ftsmc"])
    p = lambda s="": print(s, file=out)  # noqa: E731
    p(f"== gain set '{res['name']}' ==")
    p(_row("joint", range(1, n + 1), "{:>11d}"))

    p("  [1] sliding surfaces (eq. 21 FTSMC, eq. 33 LSMC): 0 < h*c1i < 1; 0 < alpha < 1 (eq. 30)")
    p(_row("h*C1 (FTSMC)", res["hC1_ftsmc"], unit="-"))
    p(_row("h*C1 (LSMC)", res["hC1_lsmc"], unit="-"))
    p(f"    0 < h*c1i < 1 for all joints: {_ok(res['hC1_ok'])}")
    alpha = res["alpha"]
    two3 = ("alpha = 2/3: eq. 30 (2/alpha = 1/(1-alpha)) holds, optimal O(h^3) of eq. 31"
            if res["alpha_is_two_thirds"] else
            f"alpha != 2/3: eq. 29 gives O(h^{min(2 / alpha, 1 / (1 - alpha)):.3g}), not the optimal O(h^3)")
    p(f"    alpha = {alpha:.6g} in (0, 1): {_ok(res['alpha_ok'])}; {two3}")

    sp = res["spectral"]
    p("  [2] Theorem 1 spectral condition on A of eq. 13 (per-joint 2x2 block [[1-L3, h], [-L4, 1]])")
    p(_row("eigenvalue |lambda| of A_i", sp["radius"], "{:>11.6f}", "-"))
    ev = sp["eigenvalues"][0]
    p(f"    eigenvalues of joint 1's block: {ev[0][0]:.6g} {'+-' if ev[0][1] else ''}"
      f"{abs(ev[0][1]):.6g}j" + ("" if ev[0][1] else f", {ev[1][0]:.6g}"))
    p(_row("rho < 1 - |lambda_max|^2", sp["rho_max"], "{:>11.6f}", "-"))
    tj = res["theorem1_joint"]
    p(_row("rho picked", [r["rho"] for r in tj], "{:>11.4g}", "- (see [3])"))
    p(f"    spectral radius < 1 (some rho in (0,1) admissible): {_ok(sp['ok'])}")

    p("  [3] inequality (14): A^T(P + P(L1+L2)P)A - (1-rho)P + Q <= 0 with P = P^T > 0")
    p("    searched per joint block (all gains diagonal => A, P, Q, Lambda_i block-diagonal,")
    p("    (14) holds iff it holds per 2x2 block); family: P from A^T P A - (1-rho)P + diag(1,w) = 0")
    p("    (scipy solve_discrete_lyapunov), Lambda_i, Q scalar*I, Nelder-Mead over rho, w, Lambda's")
    p("    minimising eta1; the winner re-verified by the max eigenvalue of (14)'s full left side.")
    seen = {}
    for i, r in enumerate(tj):
        key = json.dumps(r, sort_keys=True, default=str)
        seen.setdefault(key, []).append(i + 1)
    for key, joints in seen.items():
        r = json.loads(key)
        p(f"    joints {','.join(map(str, joints))} (n = 1): {'found' if r['found'] else 'FAIL'}")
        for line in _fmt_result_line(r):
            p(line)
    lit = res["theorem1_paper"]
    p(f"    all joints at once (n = {lit['n']}, paper-literal, common rho and multipliers): "
      f"{'found' if lit['found'] else 'FAIL'}")
    for line in _fmt_result_line(lit):
        p(line)

    p(f"  [4] predicted bounds: d1* = {res['d1']:g} rad/s^3 (--d1), beta = h*d1* = {res['beta']:.4g} rad/s^2")
    p("    eta1 = sqrt(beta5/(lambda_min(P) rho)) (Theorem 1; beta5 = beta1^2/(4 beta4) + beta2 + beta3 beta^2,")
    p("    the proof's eq. 17 — the statement's 'beta3 beta2^2' is taken as a typo); eta1 bounds")
    p("    ||[x2~ (rad/s), x3~ (rad/s^2)]||; the betas are in units of V = x~^T P x~ (scale of P is free)")
    p(_row("beta1 (n=1)", [r["betas"].get("beta1") for r in tj], unit="V per ||x~||"))
    p(_row("beta2 (n=1), the h^2 L2^2 term", [r["betas"].get("beta2") for r in tj], unit="V"))
    p(_row("beta1^2/(4 beta4) (n=1)", [r["betas"]["beta1"] ** 2 / (4 * r["betas"]["beta4"])
                                       if r["betas"] else None for r in tj], unit="V"))
    p(_row("beta3*beta^2 (n=1)", [r["betas"]["beta3"] * res["beta"] ** 2 if r["betas"] else None
                                  for r in tj], unit="V"))
    p(_row("eta1 per joint (n=1)", res["eta1_joint"], unit="rad/s^2 (bounds |x3~| = |d - z3|)"))
    p(_row("|s| <= h*eta1 (eq. 26)", res["s_bound_joint"], unit="rad/s"))
    if res["eta1_paper"] is not None:
        p(f"    eta1 paper-literal (n = {lit['n']}, whole vector): {res['eta1_paper']:.4g}")
    phi = res["phi"]
    p("    Phi(alpha) (Lemma 1, eq. 10) = 1 + a^(a/(1-a)) - a^(1/(1-a)) = "
      + (f"{phi:.6f}" if phi is not None else "n/a (alpha not in (0,1))"))
    b = res["bounds_joint"]
    jr = np.asarray(res["joint_range"])
    if b is None:
        p("    eq. 29 / eq. 35: not computed (no eta1 from Theorem 1)")
    else:
        p("    FTSMC eq. 29: rho1 = Phi max{(h eta1/c2i)^(1/a), (h c2i/(1-h c1i))^(1/(1-a))}")
        p(_row("  disturbance term (h eta1/c2)^(1/a)", b["eq29_term_disturbance"], unit="rad"))
        p(_row("  surface term", b["eq29_term_surface"], unit="rad"))
        p(_row("rho1 (eq. 29)", b["eq29_rad"], unit="rad"))
        p(_row("rho1 (eq. 29)", b["eq29_deg"], unit="deg"))
        p("    LSMC eq. 35: |e1i| <= h eta1 / c1i")
        p(_row("eq. 35", b["eq35_rad"], unit="rad"))
        p(_row("eq. 35", b["eq35_deg"], unit="deg"))
        p(_row("joint range", jr, unit=f"rad ({res['joint_range_source']})"))
        for eq, key in (("eq. 29", "eq29_rad"), ("eq. 35", "eq35_rad")):
            v = np.asarray(b[key])
            bad = [i + 1 for i in range(n) if v[i] >= jr[i]]
            if bad:
                p(f"    {eq}: VACUOUS on joints {','.join(map(str, bad))} (bound >= joint range): "
                  "the theory guarantees nothing there")
            else:
                p(f"    {eq}: below the joint range on all joints (max {np.degrees(v.max()):.4g} deg)")
        bp = res["bounds_paper"]
        if bp is not None:
            p(f"    with the paper-literal eta1 (n = {lit['n']}): eq. 29 max {max(bp['eq29_deg']):.4g} deg, "
              f"eq. 35 max {max(bp['eq35_deg']):.4g} deg")
        b0 = tj[0]["betas"]
        if b0:
            terms = {"beta1^2/(4 beta4) (h^2 L1^2 switching)": b0["beta1"] ** 2 / (4 * b0["beta4"]),
                     "beta2 (h^2 L2^2 switching)": b0["beta2"],
                     "beta3 beta^2 (disturbance rate d1*)": b0["beta3"] * res["beta"] ** 2}
            top = max(terms, key=terms.get)
            p(f"    largest term of beta5 (joint 1): {top}, {terms[top] / b0['beta5']:.0%} of beta5")
        p("    note: Theorem 1's eta1 is a conservative sufficient bound; compare it with measured")
        p("    errors, do not read it as a prediction.")
    p()


_FLAG = {"stable": "ok", "marginal": "MARG", "unstable": "UNST"}


def _delay_section(cfg: Config, out) -> dict:
    """Spectral radius of each registered law's linear closed loop for d = 0, 1, 2 ticks of delay."""
    from ..control import delay

    p = lambda s="": print(s, file=out)  # noqa: E731
    lam, law = cfg.controller.relaxation, cfg.controller.law
    d_ctl, d_plant = int(cfg.controller.actuation_delay_ticks), cfg.plant.delay_ticks
    try:
        from ..model import RobotModel

        inertia = np.diag(RobotModel.of_robot(cfg.robot).mass_matrix(np.asarray(cfg.robot.initial_position))).copy()
    except ConfigError:
        inertia = np.ones(len(cfg.robot.initial_position))  # only PD + g's radius uses it
    from ..control.laws import linear_loops

    rep = delay.delay_report(cfg.gains(), cfg.h, lam, inertia, linear_loops())
    p(f"== [6] actuation delay: closed-loop spectral radius per law (gains '{cfg.controller.gains}', "
      f"relaxation lambda = {lam:g}) ==")
    p("    linear part per joint (C2 sig^alpha, L1, L2 switching terms left out), nominal model;")
    p(f"    controller.actuation_delay_ticks {d_ctl}, the simulated plant's delay {d_plant} "
      f"(plant.profile {cfg.plant.profile}); < 1 stable, |r - 1| <= {delay.MARGINAL_TOL:g} marginal")
    if d_ctl != d_plant:
        p(f"    note: the controller assumes {d_ctl} tick(s), the simulated plant has {d_plant}")
    p(f"    {'law':<18}" + "".join(f"{'d = ' + str(d):>12}" for d in delay.DELAYS))
    for name, row in rep.items():
        if row is None:
            p(f"    {name:<18}  not analysed (no linear model, or the gain set lacks its keys)")
            continue
        p(f"    {name:<18}" + "".join(f"{row[d]['max']:>7.4f} {_FLAG[row[d]['verdict']]:<4}" for d in delay.DELAYS))
    loops = linear_loops()
    for name in loops:   # a law's own set beside the controller's (Config.own_gain_set)
        own = cfg.own_gain_set(name)
        row = delay.delay_report(cfg.gains(own), cfg.h, lam, inertia, {name: loops[name]})[name] if own else None
        if row is not None:
            p(f"    {name:<18}" + "".join(f"{row[d]['max']:>7.4f} {_FLAG[row[d]['verdict']]:<4}" for d in delay.DELAYS)
              + f"  on its own set '{own}'")
    at = (rep.get(law) or {}).get(d_ctl)
    if rep.get(law) is None:
        p(f"    configured law {law}: not analysed")
    elif at is None:
        p(f"    configured law {law} at delay {d_ctl}: not computed (delays 0-2 only)")
    else:
        p(f"    configured law {law} at the controller's delay {d_ctl}: radius {at['max']:.4f}, "
          f"{at['verdict'].upper() if at['verdict'] != 'stable' else 'stable: ok'}")
    p()
    return {law_: ({str(d): v for d, v in row.items()} if row else None) for law_, row in rep.items()}


def _bus_section(cfg: Config, out) -> tuple[dict | None, list[str], str]:
    """Bus budget of the drive layer (imported only when the config has a bus section)."""
    p = lambda s="": print(s, file=out)  # noqa: E731
    p("== [5] CAN bus budget (one control tick) ==")
    if cfg.bus is None:
        p("    no bus section in the config (offline simulation only)")
        return None, [], "no bus"
    from stoftsmc_drivers.busload import bus_budget
    from stoftsmc_drivers.busload import check_bus_budget as check

    try:
        budget = bus_budget(cfg.bus, cfg.h)
    except ConfigError as exc:
        raise ConfigError(f"{cfg.source}: {exc}") from None
    p(f"    h = {budget.get('h', cfg.h) * 1e3:g} ms; load = frame time / h; worst = maximal bit stuffing")
    p(f"    {'channel':<10}{'bitrate':>12}{'frames':>8}{'bits':>8}{'bits(worst)':>13}{'load':>8}{'worst':>8}")
    for name, ch in budget.get("channels", {}).items():
        p(f"    {name:<10}{ch['bitrate'] / 1e6:>9.3g} Mb{len(ch['frames_per_tick']):>8d}"
          f"{ch['bits_per_tick']:>8d}{ch['bits_per_tick_worst']:>13d}"
          f"{ch['load']:>8.0%}{ch['load_worst']:>8.0%}")
    if budget.get("note"):
        p(f"    note: {budget['note']}")
    try:
        warnings = list(check(cfg.bus, cfg.h))
    except ConfigError as exc:
        p("    FAIL: over capacity")
        # keep the loader's "<file>: key.path: ..." shape for the one-line CLI message
        raise ConfigError(f"{cfg.source}: {exc}") from None
    for w in warnings:
        p(f"    warning: {w}")
    p("    worst-case load within capacity: ok"
      + (f"; {len(warnings)} channel(s) above load_warn {cfg.bus.load_warn:.0%}" if warnings
         else f" and below load_warn {cfg.bus.load_warn:.0%}"))
    return budget, warnings, "warn" if warnings else "ok"


# --------------------------------------------------------------------------- entry


def run(args: argparse.Namespace) -> int:
    if args.schema:
        from ..config import schema_text

        print(schema_text())
        return 0
    if args.config and args.config_opt and args.config != args.config_opt:
        raise InputError(f"check-config: two configs given ({args.config} and --config {args.config_opt}); give one")
    path = args.config or args.config_opt
    if not path:
        raise InputError("check-config: expected a config file (check-config F or --config F), or --schema")
    cfg = load_config(path)  # ConfigError propagates: the CLI prints it, exit 2
    if not 0 <= args.rt_priority <= 99:
        raise InputError(f"--rt-priority: expected 0..99, got {args.rt_priority}")
    check_helper_priority(cfg.realtime.helper_priority, args.rt_priority, cfg.source)   # as run refuses it
    if not (args.d1 > 0 and math.isfinite(args.d1)):
        raise ConfigError(f"--d1: expected a positive number of rad/s^3, got {args.d1!r}")
    if args.gains in (None, ""):
        names = [cfg.controller.gains]
    elif args.gains == "all":
        names = list(cfg.gain_sets)
    else:
        cfg.gains(args.gains)  # raises "gains: no gain set named ..." (exit 2)
        names = [args.gains]

    out = sys.stdout
    print(f"config {cfg.source}: valid (h = {cfg.h:g} s, {1 / cfg.h:g} Hz; "
          f"controller {cfg.controller.law} with gains '{cfg.controller.gains}')", file=out)
    print(f"gain sets: {', '.join(cfg.gain_sets)}; analysed: {', '.join(names)}", file=out)
    print(file=out)
    jr, jr_src = _joint_range(cfg)
    results = {}
    try:
        for name in names:
            res = theory.analyze_gain_set(cfg.gains(name), cfg.h, args.d1, joint_range=jr)
            res["joint_range_source"] = jr_src
            results[name] = res
            _print_gain_set(res, out)
    except MissingExtra as exc:   # a controller PC without [theory]: the other checks still run
        print(f"gain theory: skipped: {exc}", file=out)

    delays = _delay_section(cfg, out)
    from .check_twomass import two_mass_section

    elastic = two_mass_section(cfg, out)

    budget, warnings, status = _bus_section(cfg, out)

    if args.json:
        doc = {
            "config": cfg.source,
            "h": cfg.h,
            "channels": (budget or {}).get("channels", {}),
            "gains": results,
            "bus": budget,
            "bus_warnings": warnings,
            "bus_status": status,
            "d1": args.d1,
            "delay": delays,
            "delay_elastic": elastic,
        }
        Path(args.json).write_text(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
        print(f"\nwrote {args.json}", file=out)
    return 0


def _jsonable(x):
    """NaN/inf → null and numpy scalars → Python, so the JSON is strict (allow_nan=False)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
