"""``stoftsmc install-systemd`` into a temporary prefix: the files it writes, and systemd-analyze verify on them."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from stoftsmc_daemon.cli import install_systemd as inst
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config_data

REPO = Path(__file__).resolve().parents[1]


def _config(tmp_path: Path, **channels) -> Path:
    d = load_config_data(REPO / "config" / "demo.yaml")
    d["bus"]["interface"] = "socketcan"
    d["bus"]["channels"] = channels
    for drive in d["bus"]["drives"]:
        drive["channel"] = "can0" if drive["channel"] == "can0" else list(channels)[-1]
    p = tmp_path / "site.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _install(tmp_path: Path, cfg: Path, *extra: str) -> Path:
    prefix = tmp_path / "root"
    assert main(["install-systemd", "--prefix", str(prefix), "--config", str(cfg), *extra]) == 0
    return prefix


def _keys(text: str, key: str) -> list[str]:
    return [line.split("=", 1)[1] for line in text.splitlines() if line.startswith(key + "=")]


def test_unit_names_this_interpreter_config_and_every_link(tmp_path, capsys):
    cfg = _config(tmp_path, can0={"channel": "can0", "bitrate": 1_000_000},
                  can1={"channel": "can7", "bitrate": 500_000, "fd": True, "data_bitrate": 2_000_000})
    prefix = _install(tmp_path, cfg)
    unit = (prefix / "etc/systemd/system/stoftsmc.service").read_text()
    exe = str(Path(sys.executable).parent / "stoftsmc")
    assert _keys(unit, "ExecStart") == [f"{exe} run --config /etc/stoftsmc/config.yaml --log-dir /var/log/stoftsmc"]
    # The commented example names the same entry point, with a trajectory.
    assert f"# ExecStart={exe} run --config /etc/stoftsmc/config.yaml --log-dir /var/log/stoftsmc " \
           "--trajectory /etc/stoftsmc/path.csv" in unit
    devices = "sys-subsystem-net-devices-can0.device sys-subsystem-net-devices-can7.device"
    assert _keys(unit, "BindsTo") == [devices]
    assert devices in _keys(unit, "After")
    assert _keys(unit, "ExecStartPre") == [
        "/lib/systemd/systemd-networkd-wait-online --timeout=60 -i can0:carrier -i can7:carrier"]
    # Faults latch; hold unless told; real time allowed.
    assert _keys(unit, "Restart") == ["no"]
    assert _keys(unit, "RestartPreventExitStatus") == ["1 2 SIGABRT SIGKILL"]
    assert "--case" not in unit and _keys(unit, "RestrictRealtime") == []
    head = unit.split("[Service]")[0]
    assert "StartLimitBurst=3" in head and "StartLimitIntervalSec=60s" in head
    assert _keys(unit, "PrivateDevices") == ["yes"] and _keys(unit, "SupplementaryGroups") == []

    net = prefix / "etc/systemd/network"
    assert sorted(p.name for p in net.iterdir()) == [
        "50-stoftsmc-can0.link", "50-stoftsmc-can0.network", "50-stoftsmc-can7.link", "50-stoftsmc-can7.network"]
    can0 = (net / "50-stoftsmc-can0.network").read_text()
    assert _keys(can0, "Name") == ["can0"]
    assert _keys(can0, "BitRate") == ["1000000"] and _keys(can0, "RestartSec") == ["100ms"]
    assert "[CAN]" in can0 and _keys(can0, "FDMode") == []
    can7 = (net / "50-stoftsmc-can7.network").read_text()
    assert _keys(can7, "BitRate") == ["500000"]
    assert _keys(can7, "FDMode") == ["yes"] and _keys(can7, "DataBitRate") == ["2000000"]
    assert _keys((net / "50-stoftsmc-can7.link").read_text(), "TransmitQueueLength") == ["128"]
    # The config: copied when it stands alone.
    assert (prefix / "etc/stoftsmc/config.yaml").read_text() == cfg.read_text()
    assert "next:" not in capsys.readouterr().out   # nothing to enable under a prefix


def test_vcan_links_are_created_by_netdev(tmp_path):
    cfg = _config(tmp_path, can0={"channel": "vcan0"}, can1={"channel": "vcan1"})
    net = _install(tmp_path, cfg) / "etc/systemd/network"
    assert _keys((net / "50-stoftsmc-vcan1.netdev").read_text(), "Kind") == ["vcan"]
    assert "[CAN]" not in (net / "50-stoftsmc-vcan1.network").read_text()
    assert not list(net.glob("*.link"))


def test_base_config_is_installed_resolved(tmp_path):
    prefix = _install(tmp_path, REPO / "config" / "demo.yaml")
    installed = prefix / "etc/stoftsmc/config.yaml"
    assert yaml.safe_load(installed.read_text()) == load_config_data(REPO / "config" / "demo.yaml")
    unit = (prefix / "etc/systemd/system/stoftsmc.service").read_text()
    # udp_multicast: no CAN links to bind to or wait for.
    assert _keys(unit, "BindsTo") == [] and _keys(unit, "ExecStartPre") == []
    assert not (prefix / "etc/systemd/network").exists()


def test_home_paths_are_bound_read_only():
    text = inst.unit_text(inst.template_text(), "/root/venv/bin/stoftsmc", ["can0"], networkd=True,
                          home_paths=["/root/.pyenv/versions/3.11.7", "/root/venv"])
    assert _keys(text, "ProtectHome") == ["tmpfs"]
    assert _keys(text, "BindReadOnlyPaths") == ["/root/.pyenv/versions/3.11.7 /root/venv"]
    plain = inst.unit_text(inst.template_text(), "/opt/s/bin/stoftsmc", ["can0"], networkd=False, home_paths=[])
    assert _keys(plain, "ProtectHome") == ["yes"] and _keys(plain, "ExecStartPre") == []


def test_temporary_folder_paths_are_bound_read_only():
    # PrivateTmp=yes gives the unit its own /tmp: a venv in a clone under /tmp is bound back in
    text = inst.unit_text(inst.template_text(), "/tmp/ci/.venv/bin/stoftsmc", ["can0"], networkd=False,
                          home_paths=[], tmp_paths=["/tmp/ci"])
    assert _keys(text, "ProtectHome") == ["yes"] and _keys(text, "PrivateTmp") == ["yes"]
    assert _keys(text, "BindReadOnlyPaths") == ["/tmp/ci"]


def test_dry_run_writes_nothing(tmp_path, capsys):
    cfg = _config(tmp_path, can0={"channel": "can0"}, can1={"channel": "can1"})
    prefix = tmp_path / "root"
    assert main(["install-systemd", "--prefix", str(prefix), "--config", str(cfg), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"--- {prefix}/etc/systemd/system/stoftsmc.service\n" in out and "BitRate=1000000" in out
    assert not prefix.exists()


def test_missing_and_bad_config_are_one_line_errors(tmp_path, capsys):
    assert main(["install-systemd", "--prefix", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"stoftsmc install-systemd: --config: no config file {tmp_path}/etc/stoftsmc/config.yaml " \
                  "(name one with --config F)\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text("h: -1\n")
    assert main(["install-systemd", "--prefix", str(tmp_path), "--config", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    # every error of the file at once, one line each, naming the file and the key
    assert lines[0] == f"stoftsmc install-systemd: {bad}: h: expected > 0, got -1.0"
    assert all(line.startswith(f"stoftsmc install-systemd: {bad}: ") for line in lines)
    assert any(line.endswith("cases: required key is missing") for line in lines)


def test_systemd_analyze_verify_is_clean(tmp_path):
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.fail("systemd-analyze not found: install Debian's `systemd` package (.ci/run does)", pytrace=False)
    cfg = _config(tmp_path, can0={"channel": "can0"}, can1={"channel": "can1"})
    unit = _install(tmp_path, cfg) / "etc/systemd/system/stoftsmc.service"
    res = subprocess.run([tool, "verify", str(unit)], capture_output=True, text=True)
    assert (res.returncode, res.stdout + res.stderr) == (0, "")


def test_socket_unit_is_installed_beside_the_service(tmp_path):
    cfg = _config(tmp_path, can0={"channel": "can0"}, can1={"channel": "can1"})
    sock = (_install(tmp_path, cfg) / "etc/systemd/system/stoftsmc.socket").read_text()
    assert _keys(sock, "ListenStream") == ["/run/stoftsmc/stoftsmc.sock"]
    assert _keys(sock, "SocketMode") == ["0660"] and _keys(sock, "SocketGroup") == ["stoftsmc"]
    # DynamicUser= fails to start when a static group has the dynamic user's name: here the socket's group
    unit = (tmp_path / "root/etc/systemd/system/stoftsmc.service").read_text()
    assert _keys(unit, "DynamicUser") == ["yes"] and _keys(unit, "User") == ["stoftsmc-daemon"]


def test_instance_writes_template_units_config_and_a_links_drop_in(tmp_path, capsys):
    cfg = _config(tmp_path, can0={"channel": "can4"}, can1={"channel": "can5"})
    prefix = _install(tmp_path, cfg, "--instance", "left")
    system = prefix / "etc/systemd/system"
    unit = (system / "stoftsmc@.service").read_text()
    exe = str(Path(sys.executable).parent / "stoftsmc")
    assert _keys(unit, "ExecStart") == [f"{exe} run --config /etc/stoftsmc/%i.yaml --log-dir /var/log/stoftsmc/%i"]
    assert _keys(unit, "LogsDirectory") == ["stoftsmc/%i"]
    # the instances' one dynamic user (the same compiled-kernel cache), not named as the socket's group
    assert _keys(unit, "User") == ["stoftsmc-daemon"] and _keys(unit, "CacheDirectory") == ["stoftsmc"]
    assert _keys(unit, "BindsTo") == [] and _keys(unit, "ExecStartPre") == []   # links are per arm
    sock = (system / "stoftsmc@.socket").read_text()
    assert _keys(sock, "ListenStream") == ["/run/stoftsmc/%i.sock"]
    drop = (system / "stoftsmc@left.service.d/50-links.conf").read_text()
    assert _keys(drop, "BindsTo") == ["sys-subsystem-net-devices-can4.device sys-subsystem-net-devices-can5.device"]
    assert _keys(drop, "ExecStartPre") == [
        "/lib/systemd/systemd-networkd-wait-online --timeout=60 -i can4:carrier -i can5:carrier"]
    assert (prefix / "etc/stoftsmc/left.yaml").is_file() and not (prefix / "etc/stoftsmc/config.yaml").exists()
    assert not (system / "stoftsmc.service").exists()
    assert main(["install-systemd", "--prefix", str(prefix), "--config", str(cfg), "--instance", "a/b"]) == 2
    assert "--instance 'a/b': expected 1-64 letters" in capsys.readouterr().err


def test_systemd_analyze_verify_socket_and_template_units(tmp_path):
    tool = shutil.which("systemd-analyze")
    if tool is None:
        pytest.fail("systemd-analyze not found: install Debian's `systemd` package (.ci/run does)", pytrace=False)
    cfg = _config(tmp_path, can0={"channel": "can0"}, can1={"channel": "can1"})
    single = _install(tmp_path, cfg) / "etc/systemd/system"
    res = subprocess.run([tool, "verify", str(single / "stoftsmc.socket"), str(single / "stoftsmc.service")],
                         capture_output=True, text=True)
    assert (res.returncode, res.stdout + res.stderr) == (0, "")
    prefix = tmp_path / "multi"
    assert main(["install-systemd", "--prefix", str(prefix), "--config", str(cfg), "--instance", "left"]) == 0
    system = prefix / "etc/systemd/system"
    res = subprocess.run([tool, "verify", str(system / "stoftsmc@.socket"), str(system / "stoftsmc@.service")],
                         capture_output=True, text=True)
    assert (res.returncode, res.stdout + res.stderr) == (0, "")
