"""`stoftsmc check-config`: exit codes, one-line errors naming the key, JSON keys, bus section."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from stoftsmc_daemon.cli import main
from tests.helpers.configs import UR5


def _write(tmp_path: Path, data, name="cfg.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data)
    return path


def _bus(channels: dict, drive_channels: list[str], load_warn=0.7) -> dict:
    nodes: dict[str, int] = {}
    drives = []
    for ch in drive_channels:
        nodes[ch] = nodes.get(ch, 0) + 1
        drives.append({"channel": ch, "node_id": nodes[ch], "gear_ratio": 100.0, "torque_constant": 0.1,
                       "rated_torque": 1.0, "current_limit": 10.0})
    return {"interface": "virtual", "load_warn": load_warn,
            "channels": {name: {"channel": dev, "bitrate": 1_000_000} for name, dev in channels.items()},
            "drives": drives}


# --------------------------------------------------------------------------- the shipped config


@pytest.fixture(scope="module")
def ur5_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cc") / "out.json"
    import contextlib
    import io

    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["check-config", str(UR5), "--json", str(out)])
    return rc, buf.getvalue(), err.getvalue(), json.loads(out.read_text())


def test_ur5_exit0_and_json_keys(ur5_run):
    rc, _text, err, doc = ur5_run
    assert rc == 0, err
    for key in ("h", "channels", "gains", "bus"):
        assert key in doc
    assert doc["h"] == 0.001
    assert doc["channels"] == {}        # ur5.yaml has no bus section
    assert doc["bus"] is None
    assert list(doc["gains"]) == ["tuned"]  # controller.gains is the default


def test_table1_json_theory_values(tmp_path):
    # Table 1 is fixed by the paper (the tuned set may be re-tuned): L3 = 0.3, L4 = 30, h = 1e-3
    # → |λ| = sqrt(0.73), ρ < 0.27 (see test_theory); h·C1 = 0.4; eq. 35 uses LSMC's c1 = 430.
    out = tmp_path / "paper.json"
    assert main(["check-config", str(UR5), "--gains", "paper", "--json", str(out)]) == 0
    g = json.loads(out.read_text())["gains"]["paper"]
    assert g["spectral"]["radius"] == pytest.approx([math.sqrt(0.73)] * 6)
    assert g["spectral"]["rho_max"] == pytest.approx([0.27] * 6)
    assert g["alpha_is_two_thirds"] is True
    assert g["hC1_ftsmc"] == pytest.approx([0.4] * 6)
    assert g["phi"] == pytest.approx(31 / 27)
    t = g["theorem1_joint"][0]
    assert t["found"] and t["ineq14_max_eig"] <= 0 and 0 < t["rho"] < 0.27
    assert t["P_eig_min"] > 0
    # eq. 35 = h·η1/c1 must be consistent with the reported η1
    assert g["bounds_joint"]["eq35_rad"][0] == pytest.approx(1e-3 * g["eta1_joint"][0] / 430.0)


def test_ur5_text_sections(ur5_run):
    _, text, _, _ = ur5_run
    for marker in ("[1]", "[2]", "[3]", "[4]", "[5]", "eq. 13", "(14)", "eq. 29", "eq. 35",
                   "Phi(alpha)", "rad", "deg", "no bus section"):
        assert marker in text, marker
    assert "FAIL" not in text


def test_gains_all_reports_both_sets(tmp_path):
    out = tmp_path / "o.json"
    assert main(["check-config", str(UR5), "--gains", "all", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["gains"]) == {"paper", "tuned", "tuned-5ms"}
    paper = doc["gains"]["paper"]
    assert paper["hC1_lsmc"] == pytest.approx([0.43, 0.43, 0.32, 0.22, 0.22, 0.22])
    # Documented finding: with Table 1 gains the eq. 29 "O(h³)" bound is vacuous (beyond the joint
    # range) and looser than the LSMC eq. 35 "O(h²)" bound, because h·η1/c2 > 1.
    b = paper["bounds_joint"]
    assert all(b["eq29_vacuous"])
    assert min(b["eq29_rad"]) > max(b["eq35_rad"])


def test_unknown_gain_set_exit2(capsys):
    assert main(["check-config", str(UR5), "--gains", "nosuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gains: no gain set named 'nosuch'" in err[0]


def test_bad_d1_exit2(capsys):
    assert main(["check-config", str(UR5), "--d1", "-1"]) == 2
    assert "--d1" in capsys.readouterr().err


def test_d1_changes_beta(tmp_path):
    out = tmp_path / "o.json"
    assert main(["check-config", str(UR5), "--d1", "1000", "--json", str(out)]) == 0
    g = json.loads(out.read_text())["gains"]["tuned"]
    assert g["d1"] == 1000 and g["beta"] == pytest.approx(1.0)  # β = h·d1*


# --------------------------------------------------------------------------- bad configs → exit 2, one line


def _one_line_err(capsys, path) -> str:
    assert main(["check-config", str(path)]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert cap.out == ""
    return lines[0]


def test_alpha_out_of_range(tmp_path, capsys, base):
    base["gains"]["tuned"]["ftsmc"]["alpha"] = 1.5
    line = _one_line_err(capsys, _write(tmp_path, base))
    assert "gains.tuned.ftsmc.alpha" in line and "1.5" in line


def test_h_times_c1_not_below_one(tmp_path, capsys, base):
    base["gains"]["paper"]["lsmc"]["C1"] = [430.0, 1000.0, 320.0, 220.0, 220.0, 220.0]
    line = _one_line_err(capsys, _write(tmp_path, base))
    assert "gains.paper.lsmc.C1[1]" in line and "h*C1" in line


def test_unknown_key(tmp_path, capsys, base):
    base["gains"]["tuned"]["ftsmc"]["C3"] = 1.0
    line = _one_line_err(capsys, _write(tmp_path, base))
    assert "gains.tuned.ftsmc.C3" in line and "unknown key" in line


def test_broken_yaml(tmp_path, capsys):
    path = _write(tmp_path, "h: 0.001\ngains: {paper: [1, 2\n")
    line = _one_line_err(capsys, path)
    assert str(path) in line and "line" in line


def test_missing_file(tmp_path, capsys):
    line = _one_line_err(capsys, tmp_path / "nope.yaml")
    assert "not found" in line


# --------------------------------------------------------------------------- bus budget section


def test_bus_two_channels_fit_with_warning(tmp_path, capsys, base):
    base["bus"] = _bus({"can0": "vcan0", "can1": "vcan1"}, ["can0"] * 3 + ["can1"] * 3, load_warn=0.5)
    base["bus"]["cia402"] = {"motor_position_pdo": False}    # with the motor encoder's TPDO3: 104 %, refused
    out = tmp_path / "o.json"
    assert main(["check-config", str(_write(tmp_path, base)), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["channels"]) == {"can0", "can1"}
    assert doc["bus"]["h"] == 0.001 and doc["bus"]["channels"] == doc["channels"]
    ch = doc["channels"]["can0"]
    for key in ("bitrate", "frames_per_tick", "bits_per_tick", "bits_per_tick_worst", "load", "load_worst"):
        assert key in ch
    # three drives per classic 1 Mbit/s bus: ~57–69 % (DESIGN §5) and below 100 % worst case
    assert 0.5 < ch["load_worst"] <= 1.0
    assert doc["bus_status"] == "warn" and len(doc["bus_warnings"]) == 2
    text = capsys.readouterr().out
    assert "warning: bus.channels.can0" in text


def test_bus_six_drives_on_one_channel_exit2(tmp_path, capsys, base):
    # DESIGN §5: SYNC + 6 RPDO + 6 TPDO per ms do not fit one classic 1 Mbit/s bus
    base["bus"] = _bus({"can0": "vcan0"}, ["can0"] * 6)
    path = _write(tmp_path, base)
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bus.channels.can0" in err[0] and str(path) in err[0]


def test_a_broken_bus_load_module_fails_the_check(tmp_path, base, monkeypatch):
    # an install defect is not reported as "not available" with exit 0
    from stoftsmc_drivers import busload

    def broken(bus_cfg, h):
        raise AttributeError("'BusConfig' object has no attribute 'statusword'")

    monkeypatch.setattr(busload, "bus_budget", broken)
    base["bus"] = _bus({"can0": "vcan0", "can1": "vcan1"}, ["can0"] * 3 + ["can1"] * 3)
    with pytest.raises(AttributeError, match="statusword"):
        main(["check-config", str(_write(tmp_path, base))])


def test_config_option_and_positional_and_shipped_name(capsys):
    assert main(["check-config", "--config", "ur5"]) == 0
    assert "valid (h = 0.001 s" in capsys.readouterr().out
    assert main(["check-config", "demo"]) == 0
    assert "valid (h = 0.001 s" in capsys.readouterr().out
    assert main(["check-config", "ur5", "--config", "demo"]) == 2
    assert "two configs given" in capsys.readouterr().err
    assert main(["check-config"]) == 2
    assert "expected a config file" in capsys.readouterr().err


def test_schema_is_json_schema_of_the_sections(capsys):
    assert main(["check-config", "--schema"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["$schema"].startswith("https://json-schema.org/") and doc["additionalProperties"] is False
    assert set(doc["properties"]) == {"base", "h", "seed", "robot", "controller", "gains", "plant", "cases",
                                      "bus", "safety", "log", "sim", "control", "telemetry", "realtime"}
    bus = doc["$defs"]["BusConfig"]["properties"]
    assert bus["protocol"].get("enum", [bus["protocol"].get("const")]) == ["cia402"] and "cia402" in bus


def test_every_error_line_is_printed_with_the_verb(tmp_path, capsys, base):
    base["seed"] = -1
    base["safety"] = {"overrun_ticks": 0}
    path = _write(tmp_path, base)
    assert main(["check-config", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"stoftsmc check-config: {path}: seed: expected >= 0, got -1",
                   f"stoftsmc check-config: {path}: safety.overrun_ticks: expected >= 1, got 0"]


def test_help_mentions_options(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["check-config", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for word in ("--json", "--gains", "--d1", "rad/s^3", "eq. 29", "eq. 35", "all"):
        assert word in text
