"""Every config error path names its key and what was expected."""

import copy

import pytest
import yaml

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.config import load_config, parse_config
from tests.helpers.configs import BASE, UR5


def broken(edit):
    data = copy.deepcopy(BASE)
    edit(data)
    return data


def test_shipped_configs_load():
    cfg = load_config(UR5)
    # law: auto with elastic joints declared (robot.joint_stiffness, the realistic plant's elastic joints)
    assert cfg.h == 0.001 and cfg.controller.law == "sto-ftsmc-ej" and cfg.plant.elastic
    paper = cfg.gains("paper")
    assert paper.sto.L1.tolist() == [300.0] * 6 and paper.sto.L2.tolist() == [44000.0] * 6
    assert paper.lsmc.C1.tolist() == [430.0, 430.0, 320.0, 220.0, 220.0, 220.0]
    assert paper.ftsmc.alpha == pytest.approx(2 / 3)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["gains"]["tuned"]["ftsmc"].update(alpha=1.5), r"gains\.tuned\.ftsmc\.alpha: expected < 1, got 1\.5"),
    (lambda d: d["gains"]["tuned"]["ftsmc"].update(alpha=0), r"gains\.tuned\.ftsmc\.alpha: expected > 0"),
    (lambda d: d["gains"]["paper"]["ftsmc"].update(C1=1000.0), r"gains\.paper\.ftsmc\.C1\[0\]: expected 0 < h\*C1 < 1"),
    (lambda d: d["gains"]["paper"]["lsmc"].update(C1=[430, 430, 320, 220, 1200, 220]), r"gains\.paper\.lsmc\.C1\[4\]: expected 0 < h\*C1 < 1"),
    (lambda d: d["gains"]["tuned"]["sto"].update(L2=-1.0), r"gains\.tuned\.sto\.L2\[0\]: expected > 0, got -1"),
    (lambda d: d["gains"]["tuned"]["sto"].update(L1=[1, 2, 3]), r"gains\.tuned\.sto\.L1: expected 6 numbers \(one per joint\), got 3"),
    (lambda d: d["gains"]["tuned"]["sto"].update(L5=1), r"gains\.tuned\.sto\.L5: unknown key"),
    (lambda d: d.update(hh=0.001), r"^hh: unknown key"),
    (lambda d: d["controller"].update(law="pid"), r"controller\.law: expected auto or one of sto-ftsmc"),
    (lambda d: d["controller"].update(gains="nope"), r"controller\.gains: no gain set named 'nope'"),
    (lambda d: d["controller"].update(relaxation=1.0), r"controller\.relaxation: expected < 1"),
    (lambda d: d["plant"].update(mass_scale="heavy"), r"plant\.mass_scale\[0\]: expected a number, got 'heavy'"),
    (lambda d: d["plant"].update(substeps=2.5), r"plant\.substeps: expected an integer"),
    (lambda d: d.update(h=0), r"^h: expected > 0"),
    (lambda d: d.pop("h"), r"^h: required key is missing"),
    (lambda d: d["cases"].update(IV={}), r"cases\.IV: unknown case"),
    (lambda d: d["cases"]["III"]["external_force"].update(end=1.0), r"cases\.III\.external_force\.end: expected after start"),
    (lambda d: d["cases"]["I"]["reference"].update(kind="spline"), r"cases\.I\.reference\.kind: expected one of"),
    (lambda d: d["robot"].update(initial_position=[0, 0]), r"robot\.initial_position: expected 6 numbers"),
    (lambda d: d["robot"].update(soft_lower=1.0, soft_upper=0.5), r"robot\.soft_lower\[0\]: expected below soft_upper\[0\]"),
    (lambda d: d.update(gains=[1, 2]), r"^gains: expected a mapping, got list"),
    (lambda d: d.update(realtime={"helper_priority": 99}), r"^realtime\.helper_priority: expected <= 98, got 99"),
    (lambda d: d.update(realtime={"helper_priority": -1}), r"^realtime\.helper_priority: expected >= 0, got -1"),
    (lambda d: d.update(realtime={"helper_priority": 1.5}), r"^realtime\.helper_priority: expected an integer"),
    (lambda d: d.update(realtime={"priority": 1}), r"^realtime\.priority: unknown key"),
])
def test_bad_values_name_the_key(edit, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(broken(edit))


def test_helper_threads_run_at_sched_fifo_1_unless_configured():
    """realtime.helper_priority: 1 in the shipped config and where the section is left out; 0 is kept (off)."""
    assert load_config(UR5).realtime.helper_priority == 1
    assert parse_config(broken(lambda d: d.pop("realtime", None))).realtime.helper_priority == 1
    assert parse_config(broken(lambda d: d.update(realtime={"helper_priority": 0}))).realtime.helper_priority == 0


def test_yaml_syntax_error_and_missing_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("h: 0.001\ngains: {paper: [\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: line \d+ column \d+"):
        load_config(bad)
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "none.yaml")


def test_yaml_1_1_exponent_without_sign_is_read_as_a_number():
    data = broken(lambda d: d["gains"]["tuned"]["sto"].update(L2="4.4e4"))
    assert parse_config(data).gains("tuned").sto.L2[0] == 44000.0


def test_base_merges_deeply_and_reports_bad_bases(tmp_path):
    derived = tmp_path / "derived.yaml"
    (tmp_path / "ur5.yaml").write_text(UR5.read_text())
    derived.write_text(yaml.safe_dump({"base": "ur5.yaml", "h": 0.002, "gains": {"only": BASE["gains"]["tuned"],
                                                                                 "paper": None},
                                       "controller": {"law": "sto-lsmc", "gains": "only"}}))
    cfg = load_config(derived)
    # mappings merge key by key; null removes an inherited key
    assert cfg.h == 0.002 and list(cfg.gain_sets) == ["tuned", "tuned-5ms", "only"]
    assert cfg.controller.law == "sto-lsmc" and cfg.controller.velocity_source == "drive"
    assert cfg.cases.keys() == load_config(UR5).cases.keys()  # from the base
    (tmp_path / "loop.yaml").write_text("base: loop.yaml\n")
    with pytest.raises(ConfigError, match="includes itself"):
        load_config(tmp_path / "loop.yaml")
    (tmp_path / "orphan.yaml").write_text("base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=r"nowhere\.yaml: config file not found"):
        load_config(tmp_path / "orphan.yaml")


def test_base_changing_one_nested_key_keeps_the_rest(tmp_path):
    derived = tmp_path / "relaxed.yaml"
    derived.write_text("base: ur5\ncontroller: {relaxation: 0.5}\nplant: {viscous: 0.0}\n")  # a shipped name
    cfg, ur5 = load_config(derived), load_config(UR5)
    assert cfg.controller.relaxation == 0.5
    assert (cfg.controller.law, cfg.controller.gains) == (ur5.controller.law, ur5.controller.gains)
    assert cfg.plant.viscous.tolist() == [0.0] * 6 and cfg.plant.coulomb.tolist() == ur5.plant.coulomb.tolist()
    # lists are replaced as a whole
    derived.write_text("base: ur5\nrobot: {initial_position: [0, 0, 0, 0, 0, 0]}\n")
    assert load_config(derived).robot.initial_position.tolist() == [0.0] * 6


def test_shipped_configs_by_name():
    assert load_config("ur5").h == 0.001 and load_config("ur5").bus is None
    assert load_config("demo").h == 0.001 and load_config("demo").bus.interface == "localcan"
    with pytest.raises(ConfigError, match=r"ur6: config file not found"):
        load_config("ur6")


def test_every_error_of_a_file_is_reported_once_per_line():
    def edit(d):
        d["gains"]["tuned"]["ftsmc"].update(alpha=1.5)
        d["plant"].update(substeps=2.5, mass_scale="heavy")
        d["robot"].update(colour="red")
        d["cases"]["III"]["external_force"].update(end=1.0)
        d.pop("h")
    with pytest.raises(ConfigError) as err:
        parse_config(broken(edit))
    lines = str(err.value).splitlines()
    assert sorted(lines) == sorted([
        "h: required key is missing",
        "robot.colour: unknown key (allowed here: armature, initial_position, joint_stiffness, motor_inertia, "
        "soft_lower, soft_upper, torque_limit, torque_rate_limit, urdf, velocity_limit)",
        "gains.tuned.ftsmc.alpha: expected < 1, got 1.5",
        "plant.substeps: expected an integer, got 2.5",
        "plant.mass_scale[0]: expected a number, got 'heavy'",
        "cases.III.external_force.end: expected after start (2 s), got 1",
    ])


def test_load_config_prefixes_every_line_with_the_file(tmp_path):
    bad = tmp_path / "two.yaml"
    bad.write_text("base: ur5\nseed: -1\nsafety: {overrun_ticks: 0}\n")
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert str(err.value).splitlines() == [f"{bad}: seed: expected >= 0, got -1",
                                          f"{bad}: safety.overrun_ticks: expected >= 1, got 0"]


def test_gain_set_lacking_the_laws_key_names_it():
    data = broken(lambda d: (d["gains"]["tuned"].pop("ftsmc"), d["controller"].update(law="sto-ftsmc")))
    with pytest.raises(ConfigError, match=r"^gains\.tuned\.ftsmc: required key is missing \(controller\.law sto-ftsmc"):
        parse_config(data)
    cfg = parse_config(broken(lambda d: (d["gains"]["tuned"].pop("ftsmc"), d["controller"].update(law="sto-lsmc"))))
    assert "ftsmc" not in cfg.gains("tuned").sections


def test_json_schema_lists_the_laws_and_refuses_unknown_keys():
    from stoftsmc_daemon.config import json_schema

    s = json_schema()
    assert s["required"] == ["h", "robot", "controller", "gains", "cases"]
    ctl = s["$defs"]["ControllerConfig"]
    assert ctl["properties"]["law"]["enum"] == ["auto", "sto-ftsmc", "sto-lsmc", "dem-ftsmc", "sto-ftsmc-dc",
                                                "sto-lsmc-dc", "sto-ftsmc-ej", "sto-ftsmc-ej-motor", "pd-gravity",
                                                "computed-torque"]
    assert ctl["additionalProperties"] is False
    assert {"type": "number", "exclusiveMinimum": 0, "maximum": 0.1}.items() <= s["properties"]["h"].items()


def test_law_auto_follows_the_controllers_actuation_delay():
    from stoftsmc_daemon.config import parse_config

    rigid = {"elastic_joints": False}
    for delay, law in ((0, "sto-ftsmc"), (1, "sto-ftsmc-dc"), (2, "sto-ftsmc-dc")):
        data = broken(lambda d: (d["controller"].update(law="auto", actuation_delay_ticks=delay), d["plant"].update(rigid)))
        assert parse_config(data).controller.law == law, delay
    data = broken(lambda d: (d["controller"].pop("law", None), d["plant"].update(rigid)))
    assert parse_config(data).controller.law == "sto-ftsmc-dc"      # default: auto, delay 1 (CSx)
    # elastic joints declared (robot.joint_stiffness; a plant whose joints bend, or none: a real arm):
    # the elastic-joint law, up to the one tick of delay it compensates
    for delay, law in ((0, "sto-ftsmc-ej"), (1, "sto-ftsmc-ej"), (2, "sto-ftsmc-dc")):
        data = broken(lambda d: d["controller"].update(law="auto", actuation_delay_ticks=delay))
        assert parse_config(data).controller.law == law, delay
    data = broken(lambda d: (d.pop("plant"), d["controller"].pop("law", None)))
    assert parse_config(data).controller.law == "sto-ftsmc-ej"
    data = broken(lambda d: (d["robot"].pop("joint_stiffness"), d["controller"].pop("law", None)))
    assert parse_config(data).controller.law == "sto-ftsmc-dc"      # the controller's model has no spring
    with pytest.raises(ConfigError, match=r"^controller\.actuation_delay_ticks: "):
        parse_config(broken(lambda d: d["controller"].update(actuation_delay_ticks=-1)))


def test_observer_velocity_needs_an_sto_law():
    data = broken(lambda d: d["controller"].update(law="dem-ftsmc", velocity_source="observer"))
    with pytest.raises(ConfigError, match=r"^controller\.velocity_source: 'observer' needs an STO law "
                                          r"\(sto-ftsmc, sto-lsmc, sto-ftsmc-dc, sto-lsmc-dc, sto-ftsmc-ej, sto-ftsmc-ej-motor\), "
                                          r"not dem-ftsmc$"):
        parse_config(data)


def test_bus_protocol_section_and_its_errors():
    from tests.helpers.drive_rig import config_dict

    cfg = parse_config(config_dict("virtual", ("a", "b")))
    assert cfg.bus.protocol == "cia402" and cfg.bus.options.statusword == "on_change"
    assert [c.name for c in cfg.bus.channels] == ["can0", "can1"] and [d.joint for d in cfg.bus.drives] == list(range(6))
    cases = [
        ({"protocol": "ethercat"}, r"bus\.protocol: expected one of cia402, got 'ethercat'"),
        ({"statusword": "every_sync"}, r"bus\.statusword: unknown key \(allowed here: brake, channels, cia402, drives, "),
        ({"cia402": {"statusword_inhibit_ms": 0.25, "nodes": 1}},
         r"bus\.cia402\.nodes: unknown key \(allowed here: drives, eds, feedback, motor_position_pdo, sdo, statusword, statusword_inhibit_ms, sync_window_ms\)"),
        ({"cia402": {"sdo": 1}}, r"bus\.cia402\.sdo: expected a list, got int"),
    ]
    for bus, message in cases:
        with pytest.raises(ConfigError, match=message):
            parse_config(config_dict("virtual", ("a", "b"), **bus))
    with pytest.raises(ConfigError) as err:
        parse_config(config_dict("udp_multicast", ("10.0.0.1", "239.1.1.1"), heartbeat_consumer_ms=50))
    assert str(err.value).splitlines() == [
        "bus.channels.can0.channel: udp_multicast needs a multicast group address (e.g. 239.74.163.2), got '10.0.0.1'",
        "bus.heartbeat_consumer_ms: expected above heartbeat_producer_ms (100 ms), got 50"]
    data = config_dict("virtual", ("a", "b"))
    data["bus"]["drives"][4]["channel"] = "can7"
    data["bus"]["drives"][2]["direction"] = 0
    with pytest.raises(ConfigError) as err:
        parse_config(data)
    assert str(err.value).splitlines() == ["bus.drives[2].direction: expected 1 or -1, got 0"]
    data["bus"]["drives"][2]["direction"] = -1
    with pytest.raises(ConfigError, match=r"^bus\.drives\[4\]\.channel: no channel named 'can7' \(have can0, can1\)$"):
        parse_config(data)


@pytest.mark.parametrize("reference, message", [
    (5, r"^cases\.I\.reference: expected a mapping, got int$"),
    ({"amplitude": 1}, r"^cases\.I\.reference\.kind: required key is missing$"),
    ({"kind": "cartesian-circle", "radius": 1, "frequency": 1, "y": 2},
     r"^cases\.I\.reference\.y: unknown key \(allowed here: axis, frequency, kind, radius\)$"),
    ({"kind": "quintic", "waypoints": [[0] * 6, [0, 0, "x", 0, 0, 0]], "segment_time": 1},
     r"^cases\.I\.reference\.waypoints\[1\]\[2\]: expected a number, got 'x'$"),
])
def test_reference_errors_name_the_kinds_keys(reference, message):
    with pytest.raises(ConfigError, match=message):
        parse_config(broken(lambda d: d["cases"]["I"].update(reference=reference)))
