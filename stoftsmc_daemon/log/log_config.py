"""The ``log:`` config section: what is kept, rotation, retention, free space, and what happens when it runs out.

Retention works like journald's ``SystemMaxUse=`` / ``MaxRetentionSec=``: after each
rotation the writer deletes the oldest *closed* files of the log folder (this run's
and earlier runs' ``{prefix}-*.mcap``) until the folder holds at most ``max_total_mb``
and no file older than ``max_age_s``; the file being written is never deleted.

Free space: at start the daemon refuses to run (exit 2) when the folder's file system
has less than ``min_free_mb`` available; while running the writer checks before each
chunk it writes and, when the next chunk could take it below ``min_free_mb``, applies
``on_full``: ``stop`` (the daemon makes a controlled stop; the log is closed and readable)
or ``drop`` (the daemon keeps controlling, logging stops, one ``log_full`` event is the
file's last message).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from stoftsmc_base.config_schema import Number, Section

LEVELS = ("full", "compact")


class LogSection(Section):
    """``log:`` keys. Sizes in MB (10^6 bytes), times in s; ``null`` switches a limit off."""

    level: Literal["full", "compact"] = Field(
        "compact", description="full: every field every tick; compact: measured inputs and state, "
                               "derived fields rebuilt by replay's code (see docs/log-format.md)")
    view_hz: Number(0, 1000) = Field(
        10.0, description="compact only: full records at this rate on /stoftsmc/cycle for Foxglove (0 = none)")
    rotate_mb: Number(0, lo_open=True) | None = Field(256.0, description="MB, start a new file past this size")
    rotate_s: Number(0, lo_open=True) | None = Field(3600.0, description="s of controller time per file")
    max_total_mb: Number(0, lo_open=True) | None = Field(
        None, description="MB, delete oldest files beyond this total (journald SystemMaxUse=)")
    max_age_s: Number(0, lo_open=True) | None = Field(
        None, description="s, delete files older than this (journald MaxRetentionSec=)")
    min_free_mb: Number(0) = Field(100.0, description="MB the file system must keep free")
    on_full: Literal["stop", "drop"] = Field(
        "stop", description="stop: controlled stop; drop: keep controlling, stop logging (with an event)")
    flush_s: Number(0.001, 10) = Field(0.25, description="s between chunk closes (a killed writer loses this much)")
    fsync: bool = Field(False, description="fsync each chunk (survives power loss, costs disk latency)")

    def logger_options(self) -> dict:
        """The :class:`~.logger.CycleLogger` keyword arguments this section means."""
        return dict(level=self.level, view_hz=self.view_hz, rotate_mb=self.rotate_mb, rotate_s=self.rotate_s,
                    max_total_mb=self.max_total_mb, max_age_s=self.max_age_s, min_free_mb=self.min_free_mb,
                    on_full=self.on_full, flush_s=self.flush_s, fsync=self.fsync)


def parse_log_section(data, path: str = "log") -> LogSection:
    """Validate ``data`` (the YAML mapping, or None) -> :class:`LogSection`; errors as one ConfigError line each."""
    from pydantic import ValidationError

    from stoftsmc_base.config_schema import error_lines
    from stoftsmc_base.errors import ConfigError

    try:
        return LogSection.model_validate({} if data is None else data)
    except ValidationError as exc:
        raise ConfigError("; ".join(f"{path}.{line}" if not line.startswith("<top>") else f"{path}{line[5:]}"
                                    for line in error_lines(exc, LogSection))) from None
