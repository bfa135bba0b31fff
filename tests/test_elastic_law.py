"""sto-ftsmc-ej closed around the realistic elastic plant: bounds from measured runs (docs/elastic-joints.md)."""

import numpy as np
import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import load_config, load_config_data, merge, parse_config
from stoftsmc_daemon.control.metrics import tracking_metrics
from stoftsmc_daemon.simulate import simulate
from tests.helpers.configs import UR5


def _cfg(**over):
    return parse_config(merge(load_config_data(UR5), over), str(UR5))


def _arm(res):
    """Metrics of the true link error (q_ref − q_true), as arrays."""
    return {k: np.asarray(v) for k, v in tracking_metrics(res.q_ref - res.q_true, res.tau, res.saturated).items()}


def test_the_shipped_config_runs_the_elastic_law_on_the_elastic_plant():
    cfg = load_config(UR5)
    assert cfg.plant.elastic and cfg.controller.law == "sto-ftsmc-ej"


def test_case_i_tracks_the_link_without_shaking_it():
    m = _arm(simulate(load_config(UR5), "I", duration=1.5))
    print("MAE", np.round(m["mae_deg"], 4), "chatter", np.round(m["chatter_nm"], 2))
    # measured (1.5 s): MAE 0.0022/0.0024/0.0024/0.0037/0.0020/0.0056 deg, chatter 2.06/2.37/1.66 N·m, no saturation
    assert np.all(m["mae_deg"] < [0.0066, 0.0072, 0.0072, 0.011, 0.006, 0.0168])
    assert np.all(m["chatter_nm"][:3] < 5.0) and np.all(m["saturated_fraction"] < 0.01)


def test_case_iii_force_on_the_tool():
    m = _arm(simulate(load_config(UR5), "III", duration=3.0))
    # measured (3 s, the force acts over 2-3 s): MAE 0.0026/0.0036/0.0029/0.0068/0.0032/0.0038 deg, chatter <= 2.54
    assert np.all(m["mae_deg"] < [0.0078, 0.0108, 0.0087, 0.0204, 0.0096, 0.0114])
    assert np.all(m["chatter_nm"][:3] < 7.5) and np.all(m["saturated_fraction"] < 0.01)


@pytest.mark.parametrize("plant, measured_max", [
    ({"joint_stiffness": [1.25e4] * 3 + [2.5e3] * 3}, 0.0062),   # the spring half as stiff as the law's model
    ({"motor_inertia": [1.2] * 3 + [0.09] * 3}, 0.0080),         # the motors twice as heavy
])
def test_robust_to_the_plants_spring_and_motor_inertia(plant, measured_max):
    m = _arm(simulate(_cfg(plant=plant), "I", duration=1.5))
    print(plant, "max MAE", np.max(m["mae_deg"]))
    assert np.max(m["mae_deg"]) < 3 * measured_max          # measured (1.5 s, Case I) in the parameter
    assert np.all(m["chatter_nm"][:3] < 15.0) and np.all(m["saturated_fraction"] < 0.01)


def test_the_rigid_law_on_the_same_plant_bangs_between_the_limits():
    # what the elastic law is for: measured 93.5 % saturated, chatter 124-131 N·m on joints 1-3 (1.5 s)
    m = _arm(simulate(load_config(UR5), "I", law="sto-ftsmc-dc", duration=1.5))
    assert np.max(m["saturated_fraction"]) > 0.5 and np.all(m["chatter_nm"][:3] > 40.0)


def test_the_elastic_law_refuses_a_single_encoder_drive():
    from tests.helpers.drive_rig import config_dict

    data = merge(config_dict("virtual", ("a", "b")), {"controller": {"law": "sto-ftsmc-ej"},
                                                     "bus": {"cia402": {"feedback": "motor"}}})
    with pytest.raises(ConfigError, match=r"bus\.cia402\.feedback: controller\.law sto-ftsmc-ej needs drive "
                                          r"feedback dual, got 'motor'"):
        parse_config(data)


def test_more_delay_than_it_compensates_is_a_config_error():
    from stoftsmc_daemon.control.controller import Controller
    from stoftsmc_daemon.model import RobotModel

    cfg = load_config(UR5)
    with pytest.raises(ConfigError, match=r"controller\.actuation_delay_ticks: sto-ftsmc-ej supports at most 1 tick"):
        Controller(RobotModel("ur5"), "sto-ftsmc-ej", cfg.gains(), cfg.h, np.full(6, 150.0), delay_ticks=2)
