"""q_motor in the cycle record: the motor-side encoder a dual-encoder drive reports beside the link's
(0x60E4:01, ``Feedback.q_motor``); schema version 3, version 2 logs still read (q_motor NaN)."""

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.log import block, codec, read_log, schema
from stoftsmc_daemon.logged_sim import simulate_logged
from tests.helpers.old_logs import old_block, old_rows

MOTOR_RAD = 2 * np.pi / 827392     # ur5.yaml's plant.motor_encoder_counts_per_rev


def test_a_version_2_full_record_decodes_with_q_motor_nan_and_the_rest_bit_for_bit():
    v2 = old_rows(2, 20, seed=4)
    assert "q_true" in v2.dtype.names and "q_motor" not in v2.dtype.names
    assert schema.record_dtype(2).itemsize == schema.RECORD_DTYPE.itemsize - 48 == 768
    got = codec.decode_cycles([schema.CDR_HEADER + r.tobytes() for r in v2], version=2)
    assert got.dtype == schema.RECORD_DTYPE and np.isnan(got["q_motor"]).all()
    for name in v2.dtype.names:
        assert got[name].tobytes() == v2[name].tobytes(), name


def test_a_version_2_compact_block_decodes_with_q_motor_nan(monkeypatch):
    v2 = old_rows(2, 30, seed=4)
    got = block.decode_block(old_block(v2, 2, monkeypatch), version=2)
    assert np.isnan(got["q_motor"]).all()
    for name in schema.compact_fields(2):
        assert got[name].tobytes() == v2[name].tobytes(), name


@pytest.mark.parametrize("level", ["full", "compact"])
def test_a_simulated_dual_encoder_log_carries_the_motor_encoder(tmp_path, level):
    import dataclasses

    cfg = load_config("ur5")          # realistic elastic plant, dual-encoder drives
    cfg = dataclasses.replace(cfg, log=cfg.log.model_copy(update={"level": level}))
    path = str(tmp_path / "d.mcap")
    res = simulate_logged(cfg, "I", None, path, duration=0.05)
    c = read_log(path).cycles
    qm = c["q_motor"]
    # whole counts of the motor encoder, its own resolution (not the link's 2^19)
    counts = qm / MOTOR_RAD
    assert np.isfinite(qm).all() and np.allclose(counts, np.round(counts), rtol=0, atol=1e-6)
    # motor and link differ by the spring's deflection: J2 0.086 deg under gravity at q0 (docs/elastic-joints.md;
    # measured: θm − q = -0.0865 deg); the first tick is the plant's static equilibrium
    assert np.degrees(qm[0, 1] - res.q_true[0, 1]) == pytest.approx(-0.086, abs=0.01)
    assert not np.array_equal(qm, c["q"])
    assert read_log(path).config["feedback"] == "dual"


def test_a_single_encoder_drive_logs_no_motor_encoder(tmp_path):
    path = str(tmp_path / "m.mcap")
    simulate_logged(load_config("ur5"), "I", "sto-ftsmc-ej-motor", path, duration=0.02, feedback="motor")
    run = read_log(path)
    assert np.isnan(run.cycles["q_motor"]).all()
    assert run.config["feedback"] == "motor"        # what the drives measured, though ur5.yaml's are dual


def test_the_tick_logs_the_masters_q_motor():
    from stoftsmc_daemon.model import RobotModel
    from tests.helpers.tick_rig import CFG, Rig

    rig = Rig(RobotModel(CFG.robot.urdf))
    rig.run(0)
    assert np.isnan(rig.log["q_motor"]).all()       # the fake master's drives report no second encoder
    rig.master.feedback.q_motor[:] = np.arange(6) * 0.25
    rig.run(1)
    assert rig.log["q_motor"][-1].tolist() == [0.0, 0.25, 0.5, 0.75, 1.0, 1.25]
