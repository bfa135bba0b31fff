"""Figures in the spirit of the paper's Figures 2–4 (and 5–10 for Cases II–III).

Each function takes ``runs``: controller name → an object with per-tick arrays
``t`` (N,), ``e1`` (N, n) rad, ``tau`` (N, n) N·m and, where known,
``tau_d_hat`` / ``tau_d_true`` (N, n) N·m. Simulation results and logs read by
replay both have that shape, so ``compare --plots`` and ``replay --plots``
draw the same figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError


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

    fig, axes = _grid(plt, n, f"Case {case}: position tracking error e1 = x_r - q")
    for name, r in runs.items():
        for i, ax in enumerate(axes):
            ax.plot(r.t, np.degrees(r.e1[:, i]), lw=0.7, label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"joint {i + 1} (deg)")
    axes[0].legend(fontsize=7)
    shade_stalls(axes, runs)
    paths.append(_save(plt, fig, out / f"case{case}-tracking-error.png"))

    est = {k: r for k, r in runs.items() if getattr(r, "tau_d_hat", None) is not None}
    if est:
        fig, axes = _grid(plt, n, f"Case {case}: disturbance estimate M(q)·z3 against the true M(q)·d")
        truth = next((r for r in est.values() if getattr(r, "tau_d_true", None) is not None), None)
        for i, ax in enumerate(axes):
            if truth is not None:
                ax.plot(truth.t, truth.tau_d_true[:, i], "k", lw=1.2, label="true (plant)")
            for name, r in est.items():
                if name in ("pd-gravity", "computed-torque"):
                    continue  # no estimator
                ax.plot(r.t, r.tau_d_hat[:, i], lw=0.7, label=name)
            ax.set_ylabel(f"joint {i + 1} (N·m)")
        axes[0].legend(fontsize=7)
        shade_stalls(axes, runs)
        paths.append(_save(plt, fig, out / f"case{case}-disturbance-estimate.png"))

    fig, axes = _grid(plt, n, f"Case {case}: control input τ (applied)")
    for name, r in runs.items():
        for i, ax in enumerate(axes):
            ax.plot(r.t, r.tau[:, i], lw=0.6, label=name)
    for i, ax in enumerate(axes):
        ax.set_ylabel(f"joint {i + 1} (N·m)")
    axes[0].legend(fontsize=7)
    shade_stalls(axes, runs)
    paths.append(_save(plt, fig, out / f"case{case}-control-input.png"))
    return paths


def shade_stalls(axes, runs: dict) -> None:
    """Shade each run's ``stalls`` ((t0, t1) s spans: ticks skipped or feedback stale), if it has any."""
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


def _save(plt, fig, path: Path) -> Path:
    for ax in fig.axes[-2:]:
        ax.set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
