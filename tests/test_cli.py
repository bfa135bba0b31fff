"""CLI exit codes, one-line errors and the stable JSON shape."""

import json
import subprocess
import sys

import pytest

from stoftsmc_daemon.cli import VERBS, main
from tests.helpers.configs import UR5


def run(*args):
    return subprocess.run([sys.executable, "-m", "stoftsmc_daemon.cli", *args], capture_output=True, text=True, timeout=300)


def test_sim_json_shape(tmp_path):
    out = tmp_path / "m.json"
    assert main(["sim", "--config", str(UR5), "--case", "II", "--controller", "sto-lsmc",
                 "--duration", "0.3", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data) == {"case", "h", "duration", "controllers"}
    assert data["case"] == "II" and data["h"] == 0.001 and data["duration"] == pytest.approx(0.3)
    m = data["controllers"]["sto-lsmc"]
    assert set(m) == {"maxe_deg", "mae_deg", "stde_deg", "chatter_nm", "saturated_fraction", "e1_of", "encoder"}
    # a simulation: e1 of the true link position, the encoder's figures beside
    assert m["e1_of"] == "q_true" and set(m["encoder"]) == {"maxe_deg", "mae_deg", "stde_deg"}
    assert all(len(v) == 6 for k, v in m.items() if k not in ("e1_of", "encoder"))


def test_compare_runs_every_registered_law_each_on_its_feedback(tmp_path, capsys):
    import numpy as np

    from stoftsmc_daemon.config import load_config
    from stoftsmc_daemon.simulate import simulate

    out = tmp_path / "c.json"
    assert main(["compare", "--config", str(UR5), "--case", "I", "--duration", "0.2", "--json", str(out)]) == 0
    assert capsys.readouterr().out.startswith("drive feedback dual; sto-ftsmc-ej-motor on motor\n")
    laws = json.loads(out.read_text())["controllers"]
    assert list(laws) == [
        "sto-ftsmc", "sto-lsmc", "dem-ftsmc", "sto-ftsmc-dc", "sto-lsmc-dc", "sto-ftsmc-ej", "pd-gravity",
        "computed-torque", "sto-ftsmc-ej-motor"]
    # the motor-only law ran on motor-only drives (ur5.yaml's are dual): its figures are that run's
    cfg = load_config(UR5)
    on = {fb: simulate(cfg, "I", law="sto-ftsmc-ej-motor", duration=0.2, feedback=fb) for fb in ("motor", "dual")}
    mae = {fb: np.degrees(np.abs(r.q_ref - r.q_true).mean(axis=0)) for fb, r in on.items()}
    assert np.allclose(laws["sto-ftsmc-ej-motor"]["mae_deg"], mae["motor"], rtol=1e-12)
    assert not np.allclose(mae["motor"], mae["dual"], rtol=1e-3)


def test_bad_config_is_one_line_and_exit_2(tmp_path):
    import yaml

    data = yaml.safe_load(UR5.read_text())
    data["gains"]["tuned"]["ftsmc"]["alpha"] = 1.5
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    p = run("sim", "--config", str(bad), "--duration", "0.1")
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "gains.tuned.ftsmc.alpha: expected < 1, got 1.5" in p.stderr
    assert "Traceback" not in p.stderr


def test_a_helper_priority_not_below_the_loops_stops_run_before_it_starts(tmp_path, capsys):
    """Exit 2 and one line naming the field; no log written: nothing started."""
    from stoftsmc_daemon.config import packaged_config

    cfg = tmp_path / "rt.yaml"
    cfg.write_text(f"base: {packaged_config('demo.yaml')}\nrealtime: {{helper_priority: 40}}\n")
    assert main(["run", "--config", str(cfg), "--duration", "0.1", "--log-dir", str(tmp_path / "logs"),
                 "--rt-priority", "40", "--no-mlock"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"stoftsmc run: {cfg}: realtime.helper_priority: expected below the loop's SCHED_FIFO "
                   "priority 40 (--rt-priority), got 40")
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("rt_args, loop_priority", [([], 50), (["--rt-priority", "60"], 60)])
def test_check_config_refuses_a_helper_priority_run_would_refuse(tmp_path, capsys, rt_args, loop_priority):
    """check-config compares realtime.helper_priority with the --rt-priority run will get (run's default 50
    when not given): the same one line and exit 2 as run, before any report; one below it is valid."""
    from stoftsmc_daemon.config import packaged_config

    cfg = tmp_path / "rt.yaml"
    cfg.write_text(f"base: {packaged_config('demo.yaml')}\nrealtime: {{helper_priority: {loop_priority}}}\n")
    assert main(["check-config", str(cfg), *rt_args]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.strip() == (f"stoftsmc check-config: {cfg}: realtime.helper_priority: expected below the loop's "
                           f"SCHED_FIFO priority {loop_priority} (--rt-priority), got {loop_priority}")
    cfg.write_text(f"base: {packaged_config('demo.yaml')}\nrealtime: {{helper_priority: {loop_priority - 1}}}\n")
    assert main(["check-config", str(cfg), *rt_args]) == 0
    assert f"config {cfg}: valid" in capsys.readouterr().out


@pytest.mark.parametrize("args, text", [
    (["sim", "--config", "missing.yaml"], "config file not found"),
    (["sim", "--config", str(UR5), "--controller", "pid"], "invalid choice"),
    (["sim", "--config", str(UR5), "--duration", "-1"], "expected a positive number"),
    (["sim", "--config", str(UR5), "--gains", "nope", "--duration", "0.1"], "no gain set named 'nope'"),
    (["frobnicate"], "invalid choice"),
])
def test_user_mistakes_exit_2(args, text, capsys):
    with pytest.raises(SystemExit) as exc:
        sys.exit(main(args))
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert text in err and "Traceback" not in err


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_verb_has_help(verb):
    p = run(verb, "--help")
    assert p.returncode == 0, p.stderr
    assert "usage: stoftsmc" in p.stdout
