"""Table 2 metrics and the chatter figures, per joint.

The paper defers the metric definitions to Du et al. (2018); the formulas used
here, over all N ticks of a run, with e1 = x_r − q in degrees::

    MAXE = max_k |e1(k)|
    MAE  = (1/N) Σ_k |e1(k)|
    STDE = sqrt((1/N) Σ_k (e1(k) − mean(e1))²)        (population standard deviation)
    chatter = sqrt((1/(N−1)) Σ_k (τ(k) − τ(k−1))²)     (N·m, applied torque)
    saturated fraction = (ticks with joint i clipped) / N

In a simulation q is the plant's true link position ``q_true`` (:func:`arm_error`): an encoder
on the motor side does not see the joint's deflection under load (0.086° on the UR5's J2 at q0
under gravity alone), so the metrics measure the arm; the errors at the encoder the law ran on
are reported beside them (:func:`encoder_table`). On a real arm q_true is NaN and q is the encoder's.
"""

from __future__ import annotations

from typing import Any

import numpy as np

FORMULAS = (
    "MAXE = max|e1|, MAE = mean|e1|, STDE = population std of e1 (deg, e1 = x_r - q over all ticks, "
    "q the true link position in a simulation, the measured one on a real arm); "
    "chatter = RMS of tau(k) - tau(k-1) (N·m, applied torque); sat = fraction of ticks in torque saturation"
)


def tracking_metrics(e1: np.ndarray, tau: np.ndarray, saturated_bits: np.ndarray) -> dict[str, list[float]]:
    """``e1`` (N, n) rad, ``tau`` (N, n) N·m, ``saturated_bits`` (N,) int → per-joint lists."""
    e = np.degrees(np.asarray(e1, dtype=np.float64))
    n = e.shape[1]
    dtau = np.diff(np.asarray(tau, dtype=np.float64), axis=0)
    chatter = np.sqrt(np.mean(dtau**2, axis=0)) if len(dtau) else np.zeros(n)
    bits = np.asarray(saturated_bits, dtype=np.int64)
    sat = np.array([np.mean((bits >> i) & 1) for i in range(n)]) if len(bits) else np.zeros(n)
    return {
        "maxe_deg": np.max(np.abs(e), axis=0).tolist(),
        "mae_deg": np.mean(np.abs(e), axis=0).tolist(),
        "stde_deg": np.std(e, axis=0).tolist(),
        "chatter_nm": chatter.tolist(),
        "saturated_fraction": sat.tolist(),
    }


def arm_error(q_ref: np.ndarray, q_true: np.ndarray | None, e1: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(x_r − q_true, True)`` where the true link position is known (every tick finite), else ``(e1, False)``."""
    if q_true is None or not np.isfinite(q_true).all():
        return e1, False
    return q_ref - q_true, True


def run_metrics(q_ref: np.ndarray, q_true: np.ndarray | None, e1: np.ndarray, tau: np.ndarray,
                saturated_bits: np.ndarray) -> dict[str, Any]:
    """:func:`tracking_metrics` on the arm's error; with a true position known, the encoder's
    MAXE/MAE/STDE beside it under ``"encoder"`` (``e1`` is the law's x_r − q_measured)."""
    arm, true = arm_error(q_ref, q_true, e1)
    m: dict[str, Any] = dict(tracking_metrics(arm, tau, saturated_bits))
    m["e1_of"] = "q_true" if true else "q"
    if true:
        enc = tracking_metrics(e1, tau[:1], saturated_bits[:1])
        m["encoder"] = {k: enc[k] for k in ("maxe_deg", "mae_deg", "stde_deg")}
    return m


def encoder_table(results: dict[str, dict[str, Any]]) -> str:
    """MAXE/MAE per joint at the encoder the law ran on, for the runs of ``results`` that have it; '' if none."""
    rows = {k: r["encoder"] for k, r in results.items() if r.get("encoder")}
    if not rows:
        return ""
    n = len(next(iter(rows.values()))["mae_deg"])
    lines = ["At the encoder (e1 = x_r - q_measured, what the law ran on; deg):", "",
             "| controller | " + " | ".join(f"J{i + 1} MAXE | J{i + 1} MAE" for i in range(n)) + " |",
             "|---|" + "---:|" * (2 * n)]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{r['maxe_deg'][i]:.4g} | {r['mae_deg'][i]:.4g}" for i in range(n))
                     + " |")
    return "\n".join(lines) + "\n"


def markdown_table(results: dict[str, dict[str, list[float]]], joint_names: list[str] | None = None) -> str:
    """A Table 2-style markdown table: one row per controller, MAXE/MAE/STDE per joint, then chatter."""
    names = list(results)
    n = len(next(iter(results.values()))["mae_deg"])
    joints = joint_names or [f"joint {i + 1}" for i in range(n)]
    lines = []
    head = "| controller | " + " | ".join(f"J{i + 1} MAXE | J{i + 1} MAE | J{i + 1} STDE" for i in range(n)) + " |"
    lines.append(head)
    lines.append("|---|" + "---:|" * (3 * n))
    for name in names:
        r = results[name]
        cells = [f"{r['maxe_deg'][i]:.4g} | {r['mae_deg'][i]:.4g} | {r['stde_deg'][i]:.4g}" for i in range(n)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("| controller | " + " | ".join(f"J{i + 1} chatter N·m" for i in range(n)) + " | max sat. fraction |")
    lines.append("|---|" + "---:|" * (n + 1))
    for name in names:
        r = results[name]
        lines.append(f"| {name} | " + " | ".join(f"{c:.3f}" for c in r["chatter_nm"]) +
                     f" | {max(r['saturated_fraction']):.4f} |")
    lines.append("")
    lines.append(f"Joints: {', '.join(joints)}. Metrics: {FORMULAS}.")
    enc = encoder_table(results)
    if enc:
        lines += ["", enc]
    return "\n".join(lines)
