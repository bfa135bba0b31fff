"""Statistics over seeds for ``compare --seeds N``: mean ± 95 % CI and paired comparisons.

Per case, law and joint the metric of each seed is one sample (runs with different seeds
differ in the plant's measurement noise only). The 95 % confidence interval of the mean is
Student's t: ``mean ± t(0.975, N−1) · s / √N``. Two laws are compared on the same seeds
(paired): the per-seed difference's mean, the paired t-test's two-sided p-value and the
sign test's (binomial, ties dropped) two-sided p-value; "lower" names the law with the
smaller mean. A p-value below 0.05 in both tests is reported as a difference ("sure").
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from .laws import compared_pairs

Samples = dict[str, dict[str, Any]]   # {law: {metric: per-seed rows of per-joint values}}

METRICS = ("mae_deg", "maxe_deg", "stde_deg", "chatter_nm", "saturated_fraction")
ALPHA = 0.05


def mean_ci(x: npt.ArrayLike) -> tuple[float, float]:
    """Mean and the half width of its 95 % t interval (0 for one sample; NaN samples propagate)."""
    from scipy import stats

    x = np.asarray(x, dtype=float)
    m = float(np.mean(x))
    if len(x) < 2:
        return m, 0.0
    return m, float(stats.t.ppf(0.975, len(x) - 1) * np.std(x, ddof=1) / math.sqrt(len(x)))


def paired(a: npt.ArrayLike, b: npt.ArrayLike) -> dict[str, Any]:
    """Paired comparison of per-seed samples ``a`` and ``b`` (same seeds, same order)."""
    from scipy import stats

    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    wins_a, wins_b = int(np.sum(d < 0)), int(np.sum(d > 0))
    n = wins_a + wins_b
    p_sign = float(stats.binomtest(wins_a, n).pvalue) if n else 1.0
    if len(d) < 2 or not np.all(np.isfinite(d)):
        p_t = float("nan")
    elif np.std(d) == 0.0:
        p_t = 1.0 if d[0] == 0.0 else 0.0
    else:
        p_t = float(stats.ttest_rel(a, b).pvalue)
    return {"mean_diff": float(np.mean(d)), "lower_wins": max(wins_a, wins_b), "seeds": len(d),
            "lower": "a" if np.mean(d) < 0 else "b", "p_t": p_t, "p_sign": p_sign,
            "sure": bool(p_t < ALPHA and p_sign < ALPHA)}


def summarize(samples: Samples) -> dict[str, dict[str, Any]]:
    """``samples[law][metric]`` = (seeds, joints) → ``{law: {metric: {"mean": [...], "ci95": [...]}}}``."""
    out: dict[str, dict[str, Any]] = {}
    for law, per in samples.items():
        out[law] = {}
        for key in METRICS:
            x = np.asarray(per[key], dtype=float)
            mc = [mean_ci(x[:, i]) for i in range(x.shape[1])]
            out[law][key] = {"mean": [m for m, _ in mc], "ci95": [c for _, c in mc]}
    return out


def comparisons(samples: Samples, metric: str = "mae_deg") -> list[dict[str, Any]]:
    """Paired comparisons of the law table's :func:`~.laws.compared_pairs` present in ``samples``,
    per joint."""
    out = []
    for a, b in compared_pairs():
        if a not in samples or b not in samples:
            continue
        xa, xb = np.asarray(samples[a][metric]), np.asarray(samples[b][metric])
        for i in range(xa.shape[1]):
            r = paired(xa[:, i], xb[:, i])
            r.update(a=a, b=b, joint=i + 1, metric=metric, lower=a if r["lower"] == "a" else b)
            out.append(r)
    return out


def _pm(m: float, c: float) -> str:
    return f"{m:.3g} ± {c:.2g}"


def markdown(summary: dict[str, dict[str, Any]], pairs: list[dict[str, Any]], case: str, seeds: list[int]) -> str:
    """Table 2 per joint as mean ± 95 % CI, chatter and saturation, then the paired comparisons."""
    laws = list(summary)
    n = len(next(iter(summary.values()))["mae_deg"]["mean"])
    lines = [f"Case {case}, {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}): mean ± 95 % CI (t) over seeds", ""]
    for key, title in (("mae_deg", "MAE (deg)"), ("maxe_deg", "MAXE (deg)"), ("stde_deg", "STDE (deg)"),
                       ("chatter_nm", "chatter (N·m RMS)")):
        lines.append(f"| {title} | " + " | ".join(f"J{i + 1}" for i in range(n)) + " |")
        lines.append("|---|" + "---:|" * n)
        for law in laws:
            s = summary[law][key]
            lines.append(f"| {law} | " + " | ".join(_pm(m, c) for m, c in zip(s["mean"], s["ci95"])) + " |")
        lines.append("")
    lines.append("| saturated ticks (max over joints, mean over seeds) | " + " | ".join(laws) + " |")
    lines.append("|---|" + "---:|" * len(laws))
    lines.append("| fraction | " + " | ".join(f"{max(summary[l]['saturated_fraction']['mean']):.4f}" for l in laws)
                 + " |")
    lines.append("")
    if pairs:
        lines.append("Paired comparisons of MAE (same seeds): lower law, seeds it is lower on, paired-t p, sign-test p; "
                     f"bold = both p < {ALPHA:g}")
        lines.append("")
        lines.append("| A vs B | " + " | ".join(f"J{i + 1}" for i in range(n)) + " |")
        lines.append("|---|" + "---|" * n)
        by_pair: dict[tuple[str, str], list[dict[str, Any]]] = {}
        for r in pairs:
            by_pair.setdefault((r["a"], r["b"]), []).append(r)
        for (a, b), rows in by_pair.items():
            cells = []
            for r in rows:
                txt = f"{r['lower']} {r['lower_wins']}/{r['seeds']}, p {r['p_t']:.2g} / {r['p_sign']:.2g}"
                cells.append(f"**{txt}**" if r["sure"] else txt)
            lines.append(f"| {a} vs {b} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
