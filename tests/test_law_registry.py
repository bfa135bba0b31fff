"""The law table: a law defined here, in the test file alone, runs through sim --out and replay --check;
one with state of its own (a row no kernel or log module names) replays a rotated series from any file."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from stoftsmc_base.config_schema import Section, Vector
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.laws import LAWS, Law, law_names, register, unregister
from stoftsmc_daemon.control.state import Row
from stoftsmc_daemon.log import read_log
from stoftsmc_daemon.log.ros2 import decode_string_msg, string_msg
from stoftsmc_daemon.log.schema import TOPIC_CONFIG
from tests.helpers.configs import BASE
from tests.helpers.tamper import tamper


class ToyGains(Section):
    Kp: Vector(0, lo_open=True)   # N·m/rad


class ToyLaw(Law):
    """τ = Kp e1 + g(q): a P + gravity law written in plain numpy."""

    name = "toy-p"
    Gains = type("Gains", (Section,), {"__annotations__": {"toy": ToyGains}})

    def set_gains(self, gains):
        self.kp = gains.toy.Kp

    def step(self, q, q_ref, v_ref, a_ref, k):
        b = self.buf
        b[K.E1] = q_ref - q
        b[K.E2] = v_ref - b[K.V]
        b[K.TAU_CMD] = self.kp * b[K.E1] + self.model.gravity(q)
        return K.saturate(b)


class ToyPiGains(Section):
    Kp: Vector(0, lo_open=True)   # N·m/rad
    Ki: Vector(0)                 # N·m/(rad·s)


class ToyPiLaw(Law):
    """τ = Kp e1 + Ki ∫e1 dt + g(q): the integral is the law's own state, a row it declares."""

    name = "toy-pi"
    Gains = type("Gains", (Section,), {"__annotations__": {"toy_pi": ToyPiGains}})
    state = (Row("e1_integral", "rad*s", True), Row("scratch", "N*m", False))
    on_gap = "integrates over one period; rate limit over the elapsed time"
    on_stale = "integrates the dead-reckoned error"

    def set_gains(self, gains):
        self.kp, self.ki = gains.toy_pi.Kp, gains.toy_pi.Ki

    def step(self, q, q_ref, v_ref, a_ref, k):
        b, own = self.buf, self.own
        b[K.E1] = q_ref - q
        b[K.E2] = v_ref - b[K.V]
        own[0] += self.h * b[K.E1]
        own[1] = self.ki * own[0]
        b[K.TAU_CMD] = self.kp * b[K.E1] + own[1] + self.model.gravity(q)
        return K.saturate(b)


@pytest.fixture
def toy():
    register(ToyLaw)
    yield ToyLaw
    unregister(ToyLaw.name)


@pytest.fixture
def toy_pi():
    register(ToyPiLaw)
    yield ToyPiLaw
    unregister(ToyPiLaw.name)


def test_a_law_with_its_own_state_replays_a_rotated_series_from_any_file(toy_pi, tmp_path, capsys):
    data = dict(BASE)
    data["gains"] = {"tuned": {**BASE["gains"]["tuned"], "toy_pi": {"Kp": 800.0, "Ki": 4000.0}}}
    data["log"] = {"rotate_s": 0.1, "min_free_mb": 0}
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(yaml.safe_dump(data))
    logs = tmp_path / "logs"
    logs.mkdir()
    assert main(["sim", "--config", str(cfg), "--case", "I", "--duration", "0.3", "--controller", "toy-pi",
                 "--out", str(logs / "pi.mcap")]) == 0
    capsys.readouterr()
    files = sorted(logs.iterdir())
    assert [f.name for f in files] == ["pi-0002.mcap", "pi-0003.mcap", "pi.mcap"]
    last = read_log([str(files[1])])
    # the run description names the block; the resume carries the law's row by its name, not zero
    assert [r["name"] for r in last.config["state_block"]["rows"]] == ["z2", "z3", "q_prev", "tau_prev", "age",
                                                                        "e1_integral"]
    assert last.config["state_block"]["rows"][-1]["unit"] == "rad*s"
    integral = np.array(last.meta["resume"]["state"]["e1_integral"])
    assert integral.shape == (6,) and np.all(integral != 0.0)
    assert main(["replay", str(logs), "--check"]) == 0
    out = capsys.readouterr().out
    assert "300 ticks re-run, tau identical bit for bit" in out and "controller state on 2 file boundaries" in out
    # the last file alone: the re-run starts from its resume state, the integral included
    assert main(["replay", str(files[1]), "--check"]) == 0
    assert "100 ticks re-run, tau identical bit for bit" in capsys.readouterr().out
    # a resume whose rows are not the law's (its state changed since): one line, exit 2
    def rename(topic, data):
        if topic != TOPIC_CONFIG:
            return data
        msg = json.loads(decode_string_msg(bytes(data)))
        msg["resume"]["state"]["e1_sum"] = msg["resume"]["state"].pop("e1_integral")
        return string_msg(json.dumps(msg))

    tamper(files[1], tmp_path / "renamed.mcap", rename)
    assert main(["replay", str(tmp_path / "renamed.mcap"), "--check"]) == 2
    err = capsys.readouterr().err
    assert "resume: state rows ['age', 'e1_sum', 'q_prev', 'tau_prev', 'z2', 'z3'], but law toy-pi keeps" in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_state_declaration_the_controller_cannot_lay_out_is_refused():
    late = type("Late", (ToyLaw,), {"name": "toy-late",
                                    "state": (Row("work", "1", False), Row("kept", "1", True))})
    with pytest.raises(ValueError, match="toy-late: its persistent state rows must come first"):
        register(late)
    taken = type("Taken", (ToyLaw,), {"name": "toy-taken", "state": (Row("tau_prev", "N*m", True),)})
    with pytest.raises(ValueError, match="toy-taken: state row name 'tau_prev' is taken"):
        register(taken)
    assert "toy-late" not in LAWS and "toy-taken" not in LAWS


def test_a_registered_law_is_simulated_logged_and_replayed_bit_exact(toy, tmp_path, capsys):
    data = dict(BASE)
    data["gains"] = {"tuned": {**BASE["gains"]["tuned"], "toy": {"Kp": 800.0}}}
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(yaml.safe_dump(data))
    log = tmp_path / "toy.mcap"
    assert main(["sim", "--config", str(cfg), "--case", "I", "--duration", "0.2", "--controller", "toy-p",
                 "--out", str(log)]) == 0
    out = capsys.readouterr().out
    assert "Case I, toy-p, gains tuned" in out
    assert main(["replay", str(log), "--check"]) == 0
    out = capsys.readouterr().out
    assert "replay --check: 200 ticks re-run, tau identical bit for bit" in out   # compact log: tau every tick
    assert "toy-p" not in law_names("paper", "baseline")   # compare runs only those groups


def test_the_config_validates_a_registered_laws_gains(toy):
    from stoftsmc_base.errors import ConfigError
    from stoftsmc_daemon.config import parse_config

    data = {**BASE, "controller": {**BASE["controller"], "law": "toy-p"}}
    with pytest.raises(ConfigError, match=r"^gains\.tuned\.toy: required key is missing \(controller\.law toy-p"):
        parse_config(data)
    data["gains"] = {"tuned": {**BASE["gains"]["tuned"], "toy": {"Kp": [1, 2]}}}
    with pytest.raises(ConfigError, match=r"^gains\.tuned\.toy\.Kp: expected 6 numbers"):
        parse_config(data)


def test_without_the_registration_the_law_and_its_key_are_unknown():
    from stoftsmc_base.errors import ConfigError
    from stoftsmc_daemon.config import parse_config

    assert "toy-p" not in LAWS
    data = {**BASE, "gains": {"tuned": {**BASE["gains"]["tuned"], "toy": {"Kp": 1.0}}}}
    with pytest.raises(ConfigError, match=r"gains\.tuned\.toy: unknown key \(allowed here: ctc, dem, elastic, elastic_motor, ftsmc, lsmc, pd, sto\)"):
        parse_config(data)


def test_a_taken_name_cannot_be_registered_twice():
    clash = type("Clash", (ToyLaw,), {"name": "sto-ftsmc"})
    with pytest.raises(ValueError, match="already registered"):
        register(clash)


def test_the_table_drives_cli_choices_and_compare():
    from stoftsmc_daemon.control.laws import compared_laws

    assert compared_laws() == ("sto-ftsmc", "sto-lsmc", "dem-ftsmc", "sto-ftsmc-dc", "sto-lsmc-dc",
                               "sto-ftsmc-ej", "pd-gravity", "computed-torque")
    assert [LAWS[n].group for n in compared_laws()] == ["paper"] * 3 + ["compensated"] * 3 + ["baseline"] * 2
    assert np.all([LAWS[n].has_observer == n.startswith("sto-") for n in LAWS])


def test_the_table_gives_compare_seeds_its_pairs():
    from stoftsmc_daemon.control.laws import compared_pairs

    assert compared_pairs() == (("sto-ftsmc", "sto-lsmc"), ("sto-ftsmc", "dem-ftsmc"), ("sto-lsmc", "dem-ftsmc"),
                                ("sto-ftsmc-dc", "sto-ftsmc"), ("sto-lsmc-dc", "sto-lsmc"),
                                ("sto-ftsmc-dc", "sto-lsmc-dc"))


def test_check_config_reports_a_law_without_a_linear_model_as_not_analysed(toy, tmp_path, capsys):
    data = dict(BASE)
    data["gains"] = {"tuned": {**BASE["gains"]["tuned"], "toy": {"Kp": 800.0}}}
    cfg = tmp_path / "toy.yaml"
    cfg.write_text(yaml.safe_dump(data))
    assert main(["check-config", str(cfg)]) == 0
    out = capsys.readouterr().out
    assert "toy-p               not analysed (no linear model" in out
    assert "sto-ftsmc-dc" in out and "sto-lsmc-dc" in out      # the registered laws are all there


def test_warm_up_all_asks_every_registered_law(monkeypatch):
    from stoftsmc_daemon import warm_up

    asked = []
    for name, law in LAWS.items():
        monkeypatch.setattr(law, "warm_up", classmethod(lambda cls, n=name: asked.append(n)))
    warm_up.warm_up_all()
    assert asked == list(LAWS)
