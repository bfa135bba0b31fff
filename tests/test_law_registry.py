"""The law table: a law defined here, in the test file alone, runs through sim --out and replay --check."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from stoftsmc_base.config_schema import Section, Vector
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.laws import LAWS, Law, law_names, register, unregister
from tests.helpers.configs import BASE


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


@pytest.fixture
def toy():
    register(ToyLaw)
    yield ToyLaw
    unregister(ToyLaw.name)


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
    with pytest.raises(ConfigError, match=r"gains\.tuned\.toy: unknown key \(allowed here: ctc, elastic, elastic_motor, ftsmc, lsmc, pd, sto\)"):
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
