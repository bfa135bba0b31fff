"""The log: section: defaults, units, one-line errors, and what it hands the logger."""

import pytest

from stoftsmc_base.errors import ConfigError
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config
from stoftsmc_daemon.log.log_config import LogSection
from tests.helpers.configs import UR5


def test_defaults_are_compact_with_rotation_and_a_free_space_reserve():
    s = LogSection()
    assert (s.level, s.view_hz, s.rotate_mb, s.rotate_s, s.max_total_mb, s.max_age_s, s.min_free_mb, s.on_full) == (
        "compact", 10.0, 256.0, 3600.0, None, None, 100.0, "stop")
    assert load_config(UR5).log == s  # the shipped config writes the defaults out


@pytest.mark.parametrize("text, line", [
    ("rotate_mb: -1", "log.rotate_mb: expected > 0, got -1.0"),
    ("on_full: halt", "log.on_full: expected one of stop, drop, got 'halt'"),
    ("level: tiny", "log.level: expected one of full, compact, got 'tiny'"),
    ("max_age: 10", "log.max_age: unknown key (allowed here: flush_s, fsync, level, max_age_s"),
    ("min_free_mb: lots", "log.min_free_mb: expected a number, got 'lots'"),
    ("view_hz: 2000", "log.view_hz: expected <= 1000, got 2000"),
])
def test_bad_values_are_one_line_naming_the_key(tmp_path, capsys, text, line):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"base: {UR5}\nlog: {{{text}}}\n")
    with pytest.raises(ConfigError, match="^" + str(cfg).replace(".", r"\.") + ": "):
        load_config(cfg)
    assert main(["check-config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert line in err and err.count("\n") == 1


def test_nulls_switch_limits_off_and_reach_the_logger():
    s = LogSection(rotate_mb=None, rotate_s=None, max_total_mb=5, max_age_s=60, on_full="drop")
    opts = s.logger_options()
    assert opts["rotate_mb"] is None and opts["rotate_s"] is None
    assert (opts["max_total_mb"], opts["max_age_s"], opts["on_full"], opts["level"]) == (5.0, 60.0, "drop", "compact")
