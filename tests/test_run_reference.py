"""Motion only when asked: which reference ``stoftsmc run`` follows (none named: hold), the
``--trajectory`` files, and faults that latch. In-process with the fake drive master."""

from __future__ import annotations

import numpy as np
import pytest

from stoftsmc_base.errors import ConfigError, InputError
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.daemon import Daemon
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.reference.choice import reference_config
from tests.fake_master import FakeMaster

CFG = load_config(packaged_config("demo.yaml"))
Q0 = np.array(CFG.robot.initial_position, dtype=float)


def _run(tmp_path, **kw):
    made = []

    def factory(bus_cfg, h):
        made.append(FakeMaster(bus_cfg, h, q0=Q0))
        return made[-1]

    d = Daemon(CFG, duration=0.2, log_dir=tmp_path, rt_priority=0, lock_memory=False, master_factory=factory, **kw)
    rep = d.run()
    return rep, read_log(rep.files)


def test_no_reference_named_holds_the_measured_pose(tmp_path):
    rep, run = _run(tmp_path)
    c = run.cycles
    assert rep.exit_code == 0 and run.config["case"].startswith("hold")
    assert np.all(c["q_ref"] == Q0) and np.all(c["v_ref"] == 0.0) and np.all(c["a_ref"] == 0.0)


def test_a_named_case_moves(tmp_path):
    _rep, run = _run(tmp_path, case="I")
    assert np.abs(run.cycles["q_ref"] - Q0).max() > 1e-4        # Case I's sinusoid leaves the start pose


def test_trajectory_csv_and_yaml_are_quintics_from_the_measured_pose(tmp_path):
    (tmp_path / "p.csv").write_text("# t,q1..q6\nt,q1,q2,q3,q4,q5,q6\n1.0,0.1,-1.2,1.4,-1.6,-1.57,0\n")
    (tmp_path / "p.yaml").write_text("segment_time: 1.0\nwaypoints:\n  - [0.1, -1.2, 1.4, -1.6, -1.57, 0]\n")
    for name in ("p.csv", "p.yaml"):
        ref_cfg = reference_config(CFG, None, tmp_path / name)
        assert ref_cfg.kind == ("csv" if name.endswith("csv") else "quintic")
    _rep, run = _run(tmp_path / "logs", trajectory=tmp_path / "p.yaml")
    c = run.cycles
    # quintic rest-to-rest over 1 s from q0: at t = 0.1 s joint 1 is 0.1·(10τ³ − 15τ⁴ + 6τ⁵), τ = 0.1
    i = int(np.nonzero(np.isclose(c["t"], 0.1))[0][0])
    assert c["q_ref"][i, 0] == pytest.approx(0.1 * (10e-3 - 15e-4 + 6e-5), rel=1e-9)
    assert "trajectory" in run.config["case"]


@pytest.mark.parametrize("text, suffix, message", [
    ("segment_time: 1.0\n", ".yaml", "waypoints"),
    ("segment_time: -1\nwaypoints: [[0, 0, 0, 0, 0, 0]]\n", ".yaml", "segment_time"),
    ("- [0, 0, 0, 0, 0, 0]\n", ".yaml", "expected a mapping with segment_time and waypoints"),
    ("1.0,0.1,0.2\n", ".csv", "expected 7 columns"),
    ("", ".txt", "expected a .csv"),
])
def test_bad_trajectory_is_one_line(tmp_path, text, suffix, message):
    f = tmp_path / f"bad{suffix}"
    f.write_text(text)
    with pytest.raises((InputError, ConfigError), match=message) as info:
        reference_config(CFG, None, f)
    assert "\n" not in str(info.value)


def test_case_and_trajectory_together_is_bad_input(capsys, tmp_path):
    with pytest.raises(SystemExit) as info:
        main(["run", "--config", str(packaged_config("demo.yaml")), "--case", "I", "--trajectory", str(tmp_path / "x.csv")])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_help_says_it_holds_unless_told(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "default: hold the measured pose" in out and "--reset-faults" in out and "--trajectory FILE" in out


def test_memory_is_locked_with_the_brakes_closed_before_enable_after_the_laws_warm_up(tmp_path, monkeypatch):
    """The page walk of the lock takes tens of ms without a SYNC: with the brakes open the arm would
    hang on the drives' last torque that long (and past a drive's SYNC window), so it runs before
    enable, once, after a warm-up has made the loop's pages present."""
    from stoftsmc_daemon import daemon as D

    made, order = [], []

    def factory(bus_cfg, h):
        made.append(FakeMaster(bus_cfg, h, q0=Q0))
        return made[-1]

    real_warm = D.warm
    monkeypatch.setattr(D, "forget", lambda names: order.append(("forget", tuple(names))))
    monkeypatch.setattr(D, "lock_touched", lambda: order.append(("lock", len(made[0].calls))) or [])
    monkeypatch.setattr(D, "warm", lambda *a: order.append(("warm", len(made[0].calls))) or real_warm(*a))
    d = Daemon(CFG, case="I", duration=0.1, log_dir=tmp_path, rt_priority=0, lock_memory=True, master_factory=factory)
    assert d.run().exit_code == 0
    calls = made[0].calls
    enabled_at = calls.index("enable")
    assert [o[0] for o in order] == ["warm", "forget", "lock", "warm"]
    assert order[1] == ("forget", D.START_UP_ONLY)
    assert order[0][1] == order[2][1] <= enabled_at < order[3][1]     # warm, lock, enable, then the run's warm-up
