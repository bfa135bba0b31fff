"""q_true in the cycle record: the plant's true link position, what the metrics measure; v1 logs still read."""

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config, load_config_data, merge, parse_config
from stoftsmc_daemon.control.metrics import run_metrics
from stoftsmc_daemon.log import block, codec, schema
from tests.helpers.old_logs import old_block, old_rows


def test_run_metrics_measure_the_link_and_report_the_encoder_beside():
    # hand-built: the encoder reads 0.1 deg behind the reference, the link 0.3 deg on joint 0
    n = 4
    q_ref = np.zeros((n, 6))
    q_meas = np.full((n, 6), -np.radians(0.1))
    q_true = np.full((n, 6), -np.radians(0.3))
    m = run_metrics(q_ref, q_true, q_ref - q_meas, np.zeros((n, 6)), np.zeros(n, dtype=np.int64))
    assert m["e1_of"] == "q_true"
    assert m["mae_deg"] == pytest.approx([0.3] * 6) and m["encoder"]["mae_deg"] == pytest.approx([0.1] * 6)
    # a real arm (q_true NaN): the encoder's error is the metric, no second table
    m = run_metrics(q_ref, np.full((n, 6), np.nan), q_ref - q_meas, np.zeros((n, 6)), np.zeros(n, dtype=np.int64))
    assert m["e1_of"] == "q" and m["mae_deg"] == pytest.approx([0.1] * 6) and "encoder" not in m


def test_a_version_1_full_record_decodes_with_q_true_nan_and_the_rest_bit_for_bit():
    v1 = old_rows(1, 20, seed=3)
    # version 1 lacks q_true and q_motor (version 3): two joint fields, 96 bytes
    assert "q_true" not in v1.dtype.names and schema.record_dtype(1).itemsize == schema.RECORD_DTYPE.itemsize - 96
    payloads = [schema.CDR_HEADER + r.tobytes() for r in v1]
    got = codec.decode_cycles(payloads, version=1)
    assert got.dtype == schema.RECORD_DTYPE and np.isnan(got["q_true"]).all()
    for name in v1.dtype.names:
        assert got[name].tobytes() == v1[name].tobytes(), name
    with pytest.raises(ValueError, match="expected 724"):   # a v3 payload is 96 bytes longer than a v1 one
        codec.decode_cycles([schema.CDR_HEADER + bytes(schema.RECORD_DTYPE.itemsize)], version=1)


def test_a_version_1_compact_block_decodes_with_q_true_nan(monkeypatch):
    v1 = old_rows(1, 30, seed=3)
    payload = old_block(v1, 1, monkeypatch)
    got = block.decode_block(payload, version=1)
    assert np.isnan(got["q_true"]).all()
    for name in schema.compact_fields(1):
        assert got[name].tobytes() == v1[name].tobytes(), name
    with pytest.raises(ValueError, match="does not hold"):
        block.decode_block(payload)                                  # read as version 3 it does not fit


def test_a_simulated_log_carries_the_plants_true_link_position(tmp_path):
    from stoftsmc_daemon.log import read_log
    from stoftsmc_daemon.logged_sim import simulate_logged

    cfg = load_config("ur5")
    data = merge(load_config_data(cfg.source), {"plant": {"elastic_joints": True}})
    cfg = parse_config(data, "elastic")
    res = simulate_logged(cfg, "II", "pd-gravity", str(tmp_path / "e.mcap"), duration=0.05)
    run = read_log(str(tmp_path / "e.mcap"))
    assert run.cycles["q_true"].tobytes() == res.q_true.tobytes()
    # the first tick's true position is the initial pose exactly; the dual-encoder drive's position is
    # the link's in whole counts of 2^19 per turn (floor), so at most one count below it
    assert np.array_equal(res.q_true[0], cfg.robot.initial_position)
    lag = res.q_true - res.q
    assert (lag >= 0).all() and (lag < 2 * np.pi / 2**19).all()
