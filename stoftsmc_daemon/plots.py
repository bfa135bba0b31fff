"""Figures in the spirit of the paper's Figures 2–4 (and 5–10 for Cases II–III).

Each function takes ``runs``: controller name → an object with per-tick arrays
``t`` (N,), ``e1`` (N, n) rad, ``tau`` (N, n) N·m and, where known,
``tau_d_hat`` / ``tau_d_true`` (N, n) N·m, ``saturated`` (N,) bits and ``flags``
(N,) log flags. Simulation results and logs read by replay both have that shape,
so ``compare --plots`` and ``replay --plots`` draw the same figures.

The tracking-error figure draws |e1| on a log scale (the STO laws sit 10–1000×
below the baselines; on a linear axis they are one line); a second figure shows
the STO laws alone on a linear axis. The true disturbance is drawn on top of the
estimates. Flagged ticks (saturation, stale feedback, overrun, fault) are marked
along the bottom of the control-input panels and the stop ramp is shaded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stoftsmc_base.errors import InputError

_STOP_RAMP = 1 << 11       # log.schema.FLAG_STOP_RAMP (not imported: the log package is optional here)


def _sliding_mode(law: str) -> bool:
    """A sliding-mode law with a disturbance estimate (STO or DEM): every law of the table but the
    conventional baselines (its ``group``)."""
    from .control.laws import LAWS

    return law in LAWS and LAWS[law].group != "baseline"


def _pyplot():
    from .extras import need

    matplotlib = need("matplotlib", "figures")
    matplotlib.use("Agg")  # files only; no display on a controller PC or in CI
    import matplotlib.pyplot as plt

    return plt


def _grid(plt, n, title):
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    fig.suptitle(title)
    return fig, axes.T.ravel()[:n]  # (a)–(f) down the columns, as the paper lays them out


def _colors(names):
    cycle = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
             "tab:gray", "tab:olive", "tab:cyan"]
    return {name: cycle[i % len(cycle)] for i, name in enumerate(names)}


def _flags(r):
    """(flagged-tick mask without the stop ramp, stop-ramp mask) of one run, or (None, None)."""
    flags = getattr(r, "flags", None)
    sat = getattr(r, "saturated", None)
    mask = np.zeros(len(r.t), dtype=bool)
    ramp = None
    if flags is not None:
        flags = np.asarray(flags, dtype=np.int64)
        ramp = (flags & _STOP_RAMP) != 0
        mask |= (flags & ~_STOP_RAMP) != 0
    if sat is not None:
        mask |= np.asarray(sat, dtype=np.int64) != 0
    return mask, ramp


def _shade_ramp(axes, r):
    _, ramp = _flags(r)
    if ramp is None or not ramp.any():
        return
    t = np.asarray(r.t)
    for ax in axes:
        ax.axvspan(t[ramp][0], t[ramp][-1], color="0.85", zorder=0, label="stop ramp")


def write_figures(runs: dict, out_dir: str | Path, case: str) -> list[Path]:
    """Write tracking-error, disturbance-estimate and control-input PNGs; return their paths."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--plots {out}: cannot create folder ({exc.strerror})") from None
    plt = _pyplot()
    paths = []
    n = next(iter(runs.values())).e1.shape[1]
    color = _colors(runs)
    first = next(iter(runs.values()))

    fig, axes = _grid(plt, n, f"Case {case}: |e1| = |x_r - q| (log scale)")
    floor = 1e-6   # deg; |e1| = 0 (whole encoder counts) drawn here
    for name, r in runs.items():
        for i, ax in enumerate(axes):
            ax.semilogy(r.t, np.maximum(np.abs(np.degrees(r.e1[:, i])), floor), lw=0.5, color=color[name], label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"joint {i + 1} (deg)")
    _shade_ramp(axes, first)
    axes[0].legend(fontsize=7, ncol=2)
    shade_stalls(axes, runs)
    paths.append(_save(plt, fig, out / f"case{case}-tracking-error.png"))

    sto = {k: r for k, r in runs.items() if _sliding_mode(k)}
    if sto and len(sto) < len(runs):
        fig, axes = _grid(plt, n, f"Case {case}: e1 of the sliding-mode laws (linear scale)")
        for name, r in sto.items():
            for i, ax in enumerate(axes):
                ax.plot(r.t, np.degrees(r.e1[:, i]), lw=0.6, color=color[name], label=name)
        for i, ax in enumerate(axes):
            ax.set_ylabel(f"joint {i + 1} (deg)")
        axes[0].legend(fontsize=7, ncol=2)
        paths.append(_save(plt, fig, out / f"case{case}-tracking-error-sliding.png"))

    est = {k: r for k, r in runs.items() if getattr(r, "tau_d_hat", None) is not None and _sliding_mode(k)}
    if est:
        fig, axes = _grid(plt, n, f"Case {case}: disturbance estimate M(q)·z3 and the true M(q)·d "
                                  "(black, on top; axes scaled to the truth)")
        truth = next((r for r in est.values() if getattr(r, "tau_d_true", None) is not None), None)
        for i, ax in enumerate(axes):
            for name, r in est.items():
                far = truth is not None and _far_off(r.tau_d_hat[:, i], truth.tau_d_true[:, i])
                # an estimate far off the truth (DEM with the drive delay) is drawn faint, behind the rest
                ax.plot(r.t, r.tau_d_hat[:, i], lw=0.5 if far else 0.7, color=color[name], alpha=0.25 if far else 1.0,
                        zorder=1 if far else 2, label=f"{name} (far off)" if far and i == 0 else name)
            if truth is not None:
                d = truth.tau_d_true[:, i]
                ax.plot(truth.t, d, "k--", lw=0.9, label="true (plant)", zorder=10)
                lo, hi = np.nanpercentile(d, [0.5, 99.5]) if np.isfinite(d).any() else (-1.0, 1.0)
                pad = max(hi - lo, 1e-3)
                ax.set_ylim(lo - pad, hi + pad)   # an estimate far off the truth (DEM) leaves the axes
            ax.set_ylabel(f"joint {i + 1} (N·m)")
        axes[0].legend(fontsize=7, ncol=2)
        shade_stalls(axes, runs)
        paths.append(_save(plt, fig, out / f"case{case}-disturbance-estimate.png"))

    fig, axes = _grid(plt, n, f"Case {case}: control input τ (applied); marks: flagged ticks (saturation, faults)")
    for name, r in runs.items():
        for i, ax in enumerate(axes):
            ax.plot(r.t, r.tau[:, i], lw=0.6, color=color[name], label=name)
    for name, r in runs.items():
        mask, _ = _flags(r)
        if mask is not None and mask.any():
            t = np.asarray(r.t)[mask]
            for ax in axes:
                lo, hi = ax.get_ylim()
                ax.plot(t, np.full(len(t), lo + 0.02 * (hi - lo)), "|", ms=4, color=color[name])
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"joint {i + 1} (N·m)")
    _shade_ramp(axes, first)
    axes[0].legend(fontsize=7, ncol=2)
    shade_stalls(axes, runs)
    paths.append(_save(plt, fig, out / f"case{case}-control-input.png"))
    return paths


def shade_stalls(axes, runs: dict) -> None:
    """Shade each run's ``stalls`` ((t0, t1) s spans: ticks skipped or feedback stale), if it has any;
    draw its ``marks`` ((t s, label): e.g. the command port's motions taking effect) as vertical lines."""
    marks = [m for r in runs.values() for m in (getattr(r, "marks", None) or ())]
    for ax in axes:
        for t, _label in marks:
            ax.axvline(t, color="tab:green", lw=0.8, ls="--")
    for t, label in marks:
        axes[0].annotate(label, (t, 1.0), xycoords=("data", "axes fraction"), fontsize=6, rotation=90,
                         va="top", ha="right", color="tab:green")
    spans = [sp for r in runs.values() for sp in (getattr(r, "stalls", None) or ())]
    t_all = [r.t for r in runs.values() if len(r.t)]
    # a stall of a few ms on a minute's axis is below a pixel: draw each at least 1/400 of the axis wide
    w_min = (max(t[-1] for t in t_all) - min(t[0] for t in t_all)) / 400.0 if t_all else 0.0
    for ax in axes:
        for t0, t1 in spans:
            ax.axvspan(t0, max(t1, t0 + w_min), color="tab:red", alpha=0.3, lw=0)
    if spans:
        axes[0].plot([], [], color="tab:red", alpha=0.25, lw=6, label="host stall (skipped / stale ticks)")
        axes[0].legend(fontsize=7)


def _far_off(est, truth) -> bool:
    """True if the estimate's RMS error is over 3× the truth's own spread (std)."""
    ok = np.isfinite(est) & np.isfinite(truth)
    if not ok.any():
        return False
    return float(np.sqrt(np.mean((est[ok] - truth[ok]) ** 2))) > 3.0 * max(float(np.std(truth[ok])), 1e-9)


def _save(plt, fig, path: Path) -> Path:
    for ax in fig.axes[-2:]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
