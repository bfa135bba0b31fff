"""config/ur5-socketcan.yaml, the file the systemd unit runs: 1 kHz on SocketCAN, check-config clean."""

from __future__ import annotations

from pathlib import Path

from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config

CONFIG = Path(__file__).resolve().parent.parent / "config" / "ur5-socketcan.yaml"


def test_deployment_config_is_1khz_socketcan_with_the_ur5_drives():
    cfg = load_config(CONFIG)
    assert cfg.h == 0.001 and cfg.bus.interface == "socketcan"
    assert [ch.channel for ch in cfg.bus.channels] == ["can0", "can1", "can2"]
    per_channel = [sum(d.channel == ch.name for d in cfg.bus.drives) for ch in cfg.bus.channels]
    # law: auto (ur5.yaml): the controller's model has the gears' springs (robot.joint_stiffness), the
    # drives are dual-encoder (bus.cia402.feedback default): the elastic-joint law
    assert per_channel == [2, 2, 2] and cfg.controller.law == "sto-ftsmc-ej"
    assert cfg.bus.cia402 is None or cfg.bus.cia402.feedback == "dual"


def test_check_config_passes_without_a_warning(capsys):
    assert main(["check-config", "--config", str(CONFIG)]) == 0
    out = capsys.readouterr()
    assert "worst-case load within capacity: ok and below load_warn 70%" in out.out
    assert "above load_warn" not in out.out and "warning" not in (out.out + out.err).lower()


def test_systemd_unit_comments_name_this_file():
    unit = (CONFIG.parent.parent / "systemd" / "stoftsmc.service").read_text()
    assert "config/ur5-socketcan.yaml" in unit
