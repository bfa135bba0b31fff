"""sto-ftsmc-ej-motor: the elastic-joint law on motor-encoder-only drives (docs/elastic-joints.md §7)."""

import numpy as np
import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import config_path, load_config_data, merge, parse_config
from stoftsmc_daemon.control.metrics import tracking_metrics
from stoftsmc_daemon.simulate import simulate

SOCKETCAN = config_path("ur5-socketcan")
MOTOR = {"bus": {"cia402": {"feedback": "motor"}}}


def _cfg(*overs):
    data = load_config_data(SOCKETCAN)
    for o in (MOTOR, *overs):
        data = merge(data, o)
    return parse_config(data, str(SOCKETCAN), base_dir=SOCKETCAN.parent)


def _arm(res):
    """Metrics of the true link error (q_ref − q_true), as arrays."""
    return {k: np.asarray(v) for k, v in tracking_metrics(res.q_ref - res.q_true, res.tau, res.saturated).items()}


def test_auto_picks_it_for_elastic_joints_seen_by_the_motor_encoder_only():
    assert _cfg().controller.law == "sto-ftsmc-ej-motor"
    assert parse_config(load_config_data(SOCKETCAN), str(SOCKETCAN)).controller.law == "sto-ftsmc-ej"   # dual


def test_case_i_tracks_the_link_from_the_motor_side():
    m = _arm(simulate(_cfg(), "I", duration=1.5))
    print("MAE", np.round(m["mae_deg"], 4), "chatter", np.round(m["chatter_nm"], 2))
    # measured (1.5 s): MAE 0.0047/0.0189/0.0051/0.0135/0.0048/0.0079 deg, chatter 1.65/1.79/1.57 N·m, no
    # saturation; bound: 3x that, and the 0.05 deg for a motor-side encoder
    measured = np.array([0.0047, 0.0189, 0.0051, 0.0135, 0.0048, 0.0079])
    assert np.all(m["mae_deg"] < np.minimum(3 * measured, 0.05))
    assert np.all(m["chatter_nm"][:3] < 5.0) and np.all(m["saturated_fraction"] < 0.01)


def test_without_the_deflection_model_the_link_hangs_off_by_its_spring():
    # the controller's springs 1000x stiffer: δ̂ ≈ 0, the law tracks the motor angle and J2 hangs ~0.09 deg low
    stiff = {"robot": {"joint_stiffness": [2.5e7] * 3 + [5e6] * 3}}
    m = _arm(simulate(_cfg(stiff), "I", duration=1.5))
    assert m["mae_deg"][1] > 0.05


def test_it_needs_the_controllers_spring_model():
    with pytest.raises(ConfigError, match=r"^robot\.joint_stiffness: sto-ftsmc-ej-motor needs robot\.joint_stiffness"):
        simulate(_cfg({"robot": {"joint_stiffness": None}, "controller": {"law": "sto-ftsmc-ej-motor"}}), "I",
                 duration=0.01)
