"""Plant physics, references and closed-loop behaviour of the offline simulator."""

import dataclasses

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.plant import Plant
from stoftsmc_daemon.reference.kinds import Sinusoid, TimedWaypoints, make_reference
from stoftsmc_daemon.simulate import simulate
from tests.helpers.configs import UR5


def reference_config(data: dict, base_dir=None):
    from pydantic import TypeAdapter

    from stoftsmc_daemon.reference.kinds import ReferenceConfig

    return TypeAdapter(ReferenceConfig).validate_python(data, context={"base_dir": base_dir})


# The paper's plant and law as these tests were written for: the ideal profile, lambda = 0
# (config/ur5.yaml ships the realistic profile with lambda = 0.9; tests/test_plant_realistic.py).
_SHIPPED = load_config(UR5)
CFG = dataclasses.replace(_SHIPPED, plant=_SHIPPED.plant.model_copy(update=dict(profile="ideal"))).with_controller(
    relaxation=0.0, law="sto-ftsmc", actuation_delay_ticks=0)


def ideal_plant(integrator="continuous", **changes):
    pc = CFG.plant.model_copy(update=dict(mass_scale=np.ones(6), inertia_scale=np.ones(6), **changes))
    return Plant(RobotModel("ur5"), pc, CFG.h, None, 0, integrator)


def test_gravity_compensation_holds_the_ideal_arm_still():
    plant = ideal_plant(viscous=np.zeros(6), coulomb=np.zeros(6))
    q0 = CFG.robot.initial_position
    plant.reset(q0)
    model = RobotModel("ur5")
    for _ in range(500):
        plant.step(model.gravity(plant.q).copy())
    assert np.max(np.abs(plant.v)) < 1e-9 and np.max(np.abs(plant.q - q0)) < 1e-9


@pytest.mark.parametrize("integrator", ["continuous", "discrete"])
def test_friction_is_stable_and_dissipative(integrator):
    plant = ideal_plant(integrator)
    model = RobotModel("ur5")
    plant.reset(CFG.robot.initial_position, v0=np.full(6, 0.5))
    for _ in range(3000):
        plant.step(model.gravity(plant.q).copy())
    # Coulomb + viscous friction stop every joint within 3 s, without blowing up.
    assert np.all(np.isfinite(plant.v)) and np.max(np.abs(plant.v)) < 0.02


def test_encoder_reports_whole_counts():
    plant = ideal_plant(velocity_noise=0.0)
    plant.reset(np.array([0.1, -0.2, 0.3, 1e-7, -1e-7, 2.0]))
    qm, vm = plant.measure()
    counts = qm / plant.resolution
    assert np.allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(np.abs(qm - plant.q) <= plant.resolution) and np.all(qm <= plant.q)
    assert np.array_equal(vm, plant.v)


def test_payload_torque_is_jacobian_transpose_of_its_weight():
    cfg = CFG
    plant = Plant.from_config(cfg, "II")
    q = cfg.robot.initial_position
    tau = plant.external_torque(q, 10.0, np.zeros(6))
    p = cfg.cases["II"].payload
    J = plant.model.tool_jacobian(q)
    f = np.array([0, 0, -9.81 * p.mass])
    r = plant.model.tool_pose(q).rotation @ p.com
    assert tau == pytest.approx(J.T @ np.concatenate([f, np.cross(r, f)]))
    assert np.all(plant.external_torque(q, 0.5, np.zeros(6)) == 0.0)  # before t0


def test_references_start_at_rest_at_q0():
    q0 = np.arange(6) * 0.1
    for ref in (Sinusoid(q0, np.full(6, 0.3), np.full(6, 0.5)),
                TimedWaypoints(q0, [1.0, 2.0], [q0 + 0.2, q0 - 0.1])):
        x, xd, _ = ref.table(np.array([0.0]))
        assert x[0] == pytest.approx(q0) and xd[0] == pytest.approx(np.zeros(6))
    wp = TimedWaypoints(q0, [1.0, 2.0], [q0 + 0.2, q0 - 0.1])
    x, xd, xdd = wp.table(np.array([1.0, 0.5, 5.0]))
    assert x[0] == pytest.approx(q0 + 0.2) and xd[0] == pytest.approx(np.zeros(6))
    assert x[1] == pytest.approx(q0 + 0.1)        # quintic midpoint
    assert xd[1] == pytest.approx(np.full(6, 0.2 * 30 / 16))  # 30τ²(1−τ)²/T at τ = ½
    assert x[2] == pytest.approx(q0 - 0.1) and xdd[2] == pytest.approx(np.zeros(6))


@pytest.mark.parametrize("law, bound_deg", [
    ("sto-ftsmc", 0.05), ("sto-lsmc", 0.05), ("dem-ftsmc", 0.05),
    ("pd-gravity", 1.0), ("computed-torque", 3.0),
])
def test_closed_loop_error_bound(law, bound_deg):
    res = simulate(CFG, "I", law=law, duration=2.0)
    assert np.degrees(np.max(np.abs(res.e1))) < bound_deg
    assert np.mean(res.saturated != 0) < 0.01


def test_same_seed_same_bits_other_seed_differs():
    a = simulate(CFG, "III", duration=0.5, seed=7)
    b = simulate(CFG, "III", duration=0.5, seed=7)
    c = simulate(CFG, "III", duration=0.5, seed=8)
    for name in ("q", "e1", "tau", "z3"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.tau, c.tau)


def test_cartesian_circle_reference_traces_the_tool_circle():
    from stoftsmc_daemon.reference.kinds import make_reference

    model = RobotModel("ur5")
    q0 = CFG.robot.initial_position
    ref = make_reference(reference_config({"kind": "cartesian-circle", "radius": 0.05, "frequency": 0.5, "axis": "x"}),
                         q0, model=model, h=CFG.h, duration=2.0)
    start = model.tool_pose(q0).translation.copy()
    x, xd, _ = ref.table(np.arange(0, 2000, 50) * CFG.h)
    centre = start - np.array([0.0, 0.05, 0.0])
    for q in x:
        p = model.tool_pose(q).translation
        assert abs(np.linalg.norm(p - centre) - 0.05) < 1e-4 and abs(p[0] - start[0]) < 1e-4
    assert xd[0] == pytest.approx(np.zeros(6))


def test_cartesian_circle_is_periodic_and_consistent_past_any_duration():
    model = RobotModel("ur5")
    q0 = CFG.robot.initial_position
    h = 0.005
    ref = make_reference(reference_config({"kind": "cartesian-circle", "radius": 0.05, "frequency": 1.0}),
                         q0, model=model, h=h, duration=1.0)
    times = np.arange(0, 1000) * h            # 5 s: five periods, well past the case duration
    x, xd, xdd = ref.table(times)
    period = 200                                # ticks of 1 / (1 Hz) at 5 ms
    assert np.array_equal(x[period:2 * period], x[3 * period:4 * period])
    assert np.array_equal(xd[period + 1:], xd[1:-period])
    # velocity and acceleration are the derivatives of the position, also across the wrap
    k = np.arange(period - 5, 4 * period)
    assert np.max(np.abs((x[k + 1] - x[k - 1]) / (2 * h) - xd[k])) < 1e-9
    assert np.max(np.abs((x[k + 1] - 2 * x[k] + x[k - 1]) / h**2 - xdd[k])) < 1e-6
    assert np.max(np.abs(xd[4 * period:])) > 0.01            # still moving after 4 s
    for q in x[::37]:                                        # and still on the circle, same orientation
        pose = model.tool_pose(q)
        assert abs(pose.translation[0] - model.tool_pose(q0).translation[0]) < 1e-4
        assert np.allclose(pose.rotation, model.tool_pose(q0).rotation, atol=1e-4)


def test_relative_csv_path_is_read_from_the_config_files_folder(tmp_path, monkeypatch):
    import yaml

    folder = tmp_path / "site"
    folder.mkdir()
    (folder / "wp.csv").write_text("1.0,0.1,0,0,0,0,0\n")
    data = yaml.safe_load(UR5.read_text())
    data["cases"]["I"]["reference"] = {"kind": "csv", "path": "wp.csv"}
    (folder / "arm.yaml").write_text(yaml.safe_dump(data))
    monkeypatch.chdir(tmp_path)                              # not the config's folder
    cfg = load_config(folder / "arm.yaml")
    assert cfg.cases["I"].reference.path == str(folder.resolve() / "wp.csv")
    ref = make_reference(cfg.cases["I"].reference, np.zeros(6))
    assert ref.table(np.array([2.0]))[0][0] == pytest.approx([0.1, 0, 0, 0, 0, 0])


def test_any_urdf_path_works(tmp_path):
    from stoftsmc_daemon.model import example_robot_data_urdf

    urdf = tmp_path / "arm.urdf"
    urdf.write_text(example_robot_data_urdf().read_text())
    cfg = dataclasses.replace(CFG, robot=CFG.robot.model_copy(update={"urdf": str(urdf)}))
    res = simulate(cfg, "I", duration=0.2)
    assert RobotModel(str(urdf)).urdf_path == urdf.resolve()
    assert np.degrees(np.max(np.abs(res.e1))) < 0.05


def test_csv_waypoints_reference_and_its_errors(tmp_path):
    from stoftsmc_base.errors import ConfigError
    from stoftsmc_daemon.reference.kinds import make_reference

    q0 = np.zeros(6)
    path = tmp_path / "wp.csv"
    path.write_text("t,q1,q2,q3,q4,q5,q6\n# a comment\n1.0,0.1,0,0,0,0,0\n2.0,0.1,0.2,0,0,0,0\n")
    ref = make_reference(reference_config({"kind": "csv", "path": str(path)}), q0)
    x, xd, _ = ref.table(np.array([1.0, 2.0, 3.0]))
    assert x[0] == pytest.approx([0.1, 0, 0, 0, 0, 0]) and x[2] == pytest.approx([0.1, 0.2, 0, 0, 0, 0])
    assert xd == pytest.approx(np.zeros((3, 6)))
    path.write_text("1.0,0.1,0,0\n")
    with pytest.raises(ConfigError, match=r"wp\.csv:1: expected 7 columns"):
        make_reference(reference_config({"kind": "csv", "path": str(path)}), q0)
    path.write_text("1.0,0,0,0,0,0,0\n0.5,0,0,0,0,0,0\n")
    with pytest.raises(ConfigError, match="must increase strictly"):
        make_reference(reference_config({"kind": "csv", "path": str(path)}), q0)


def test_armature_adds_the_drives_rotor_inertia_to_the_diagonal_of_m_and_to_the_dynamics():
    q = np.array(CFG.robot.initial_position)
    a = np.array([0.6, 0.6, 0.6, 0.045, 0.045, 0.045])
    bare, armed = RobotModel("ur5"), RobotModel("ur5", armature=a)
    m0 = bare.mass_matrix(q).copy()
    np.testing.assert_allclose(armed.mass_matrix(q), m0 + np.diag(a), atol=1e-12)
    tau, v = np.array([5.0, -3.0, 2.0, 1.0, -0.5, 0.2]), np.zeros(6)
    np.testing.assert_allclose(armed.aba(q, v, tau), np.linalg.solve(m0 + np.diag(a), tau - bare.nle(q, v)),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(armed.minverse(q), np.linalg.inv(m0 + np.diag(a)), rtol=1e-9, atol=1e-12)


def test_armature_of_the_wrong_length_names_the_field_and_the_joint_count():
    from stoftsmc_base.errors import ConfigError

    want = r"^robot\.armature: expected 6 values \(one per joint of ur5\.urdf\), got 3$"
    with pytest.raises(ConfigError, match=want):
        RobotModel("ur5", armature=[0.1, 0.1, 0.1])
