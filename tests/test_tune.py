"""stoftsmc tune: a local SQLite study filled by two worker processes; the chosen set written into the YAML."""

from __future__ import annotations

import importlib
import sqlite3

import yaml

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config
from tests.helpers.configs import UR5

optuna = importlib.import_module("optuna")   # the [tune] extra; [test] installs it


def test_two_workers_share_one_sqlite_study_and_the_set_is_written(tmp_path, capsys):
    cfg = tmp_path / "ur5.yaml"
    # rigid joints: a rigid law's study (on the shipped elastic joints it has no feasible trial)
    text = UR5.read_text()
    assert "\n  elastic_joints: null" in text
    cfg.write_text(text.replace("\n  elastic_joints: null", "\n  elastic_joints: false"))
    db = tmp_path / "t.db"
    assert main(["tune", "--config", str(cfg), "--law", "sto-lsmc-dc", "--trials", "4", "--jobs", "2",
                 "--storage", f"sqlite:///{db}", "--cases", "I", "--duration", "0.05", "--name", "tuned-test",
                 "--out", str(tmp_path / "out"), "--write"]) == 0
    out = capsys.readouterr().out
    assert "sto-lsmc-dc: 4 trials" in out and (tmp_path / "out" / "pareto-sto-lsmc-dc.png").stat().st_size > 0
    with sqlite3.connect(db) as con:   # both workers wrote into the one study
        assert con.execute("select count(*) from trials where state = 'COMPLETE'").fetchone()[0] == 4
        # trial 0 is the config's own set (feasible), so a set is always written
        first = con.execute("select param_value from trial_params p join trials t using (trial_id) "
                            "where t.number = 0 and p.param_name = 'sto.L4'").fetchone()[0]
    assert first == 200.0                                     # tuned's L4
    assert "wrote gain set 'tuned-test'" in out
    text = cfg.read_text()
    assert "# Units are SI throughout" in text                 # comments kept
    c = load_config(str(cfg))
    assert "tuned-test" in c.gain_sets and c.gains("tuned-test").lsmc.C1.shape == (6,)
    assert yaml.safe_load(text)["gains"]["tuned"] == yaml.safe_load(UR5.read_text())["gains"]["tuned"]


def test_tune_rejects_bad_numbers_with_one_line(capsys):
    assert main(["tune", "--config", str(UR5), "--law", "sto-ftsmc", "--trials", "0"]) == 2
    assert "--trials/--jobs: expected positive numbers" in capsys.readouterr().err
