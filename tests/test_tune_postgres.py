"""stoftsmc tune on a real PostgreSQL server (Debian's package, started here): two worker processes, one study."""

from __future__ import annotations

import importlib
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from stoftsmc_daemon.cli import main
from tests.helpers.configs import UR5
from tests.helpers.postgres import Server, pg_bin

optuna = importlib.import_module("optuna")   # the [tune] extra; [test] installs it


@pytest.fixture
def postgres():
    if pg_bin() is None:
        pytest.skip("PostgreSQL server binaries not installed (Debian package postgresql)")
    root = Path(tempfile.mkdtemp(prefix="stoftsmc-pg-"))
    os.chmod(root, 0o755)                       # the server may run as another user (see Server)
    server = Server(root / "pg")
    try:
        yield server.start()
    finally:
        server.stop()
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_tune_the_elastic_law_on_one_postgres_study(postgres, tmp_path, capsys):
    assert main(["tune", "--config", str(UR5), "--law", "sto-ftsmc-ej", "--trials", "5", "--jobs", "2",
                 "--storage", postgres.url, "--study", "ej-pg", "--cases", "I", "--duration", "0.05",
                 "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "sto-ftsmc-ej: 5 trials" in out
    study = optuna.load_study(study_name="ej-pg", storage=postgres.url)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(done) == 5
    # trial 0 (the config's own set) in the calling process, the other four split over two workers
    pids = {t.user_attrs["worker_pid"] for t in done}
    assert len(pids) == 3 and os.getpid() in pids
    first = min(done, key=lambda t: t.number)
    assert first.params["elastic.Kf.scale"] == 1.0 and first.params["elastic.relaxation"] == 0.97
    assert all(c <= 0 for c in first.user_attrs["constraints"])   # the shipped set is feasible
