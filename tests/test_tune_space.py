"""tune's search space comes from the gain sections (each declares its rules), not from law names.

A recording trial stands in for Optuna's: the parameter names, bounds and scales are compared
with values worked out by hand from demo.yaml's gain sets and h = 1 ms.
"""

from __future__ import annotations

import numpy as np

from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.control.laws import law_class
from stoftsmc_daemon.tuning import base_params, trial_gain_set

CFG = load_config(packaged_config("demo.yaml"))


class Recording:
    """Answers each suggestion with its lower bound and keeps (low, high, log) by name."""

    def __init__(self, h: float):
        self.user_attrs_h = h
        self.asked: dict[str, tuple[float, float, bool]] = {}

    def suggest_float(self, name, low, high, log=False):
        self.asked[name] = (low, high, log)
        return low


def _set_for(law: str):
    for name in (CFG.controller.gains, *CFG.gain_sets):
        gs = CFG.gain_sets[name]
        if not gs.missing_for(law_class(law)):
            return gs
    raise LookupError(law)


def test_sto_ftsmc_searches_the_observer_around_its_values_c1_below_1_over_h_and_alpha_inside_0_1():
    base = _set_for("sto-ftsmc")
    t = Recording(CFG.h)
    gs = trial_gain_set(t, "sto-ftsmc", base)
    l1 = float(np.max(base.sto.L1))
    assert t.asked["sto.L1"] == (l1 / 30.0, l1 * 10.0, True)
    assert t.asked["sto.L3"] == (0.05, 1.5, False)
    assert t.asked["ftsmc.C1"] == (10.0, 0.9 / CFG.h, True)
    assert t.asked["ftsmc.alpha"] == (0.5, 0.9, False)
    assert np.array_equal(gs.ftsmc.C1, np.full(6, 10.0)) and gs.ftsmc.alpha == 0.5   # one number per joint
    assert set(t.asked) == {f"sto.L{i}" for i in range(1, 5)} | {"ftsmc.C1", "ftsmc.C2", "ftsmc.alpha"}


def test_pd_gravity_scales_its_per_joint_gains_and_the_start_is_scale_1():
    base = _set_for("pd-gravity")
    t = Recording(CFG.h)
    gs = trial_gain_set(t, "pd-gravity", base)
    assert t.asked == {"pd.Kp.scale": (0.2, 5.0, True), "pd.Kd.scale": (0.2, 5.0, True)}
    assert np.allclose(gs.pd.Kp, 0.2 * np.asarray(base.pd.Kp))
    assert base_params("pd-gravity", base, CFG.h) == {"pd.Kp.scale": 1.0, "pd.Kd.scale": 1.0}


def test_the_start_is_clamped_into_each_search():
    base = _set_for("sto-ftsmc")
    p = base_params("sto-ftsmc", base, CFG.h)
    assert p["ftsmc.C1"] == min(max(float(np.max(base.ftsmc.C1)), 10.0), 900.0)
    assert p["ftsmc.alpha"] == min(max(float(base.ftsmc.alpha), 0.5), 0.9)
