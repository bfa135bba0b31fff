"""Run logs: one MCAP per run (or a rotated series), written off the 1 kHz loop, read back for replay.

Public API::

    CycleLogger(path_or_dir, config, *, rotate_mb=None, rotate_s=None, prefix="run", ...)
        .start() / .record / .commit() / .event(level, kind, reason, tick=None) / .close() -> list[str]
    read_log(paths, *, allow_truncated=False) -> LoggedRun(.config, .cycles, .events, .files, ...)
    recover(src, dst) -> RecoverReport

Channels: ``/stoftsmc/cycle`` (ROS 2 CDR, ``ros2msg`` schema, one per tick),
``/stoftsmc/config`` and ``/stoftsmc/events`` (JSON with a jsonschema). Field table,
units and flag bits: :mod:`.schema`.

Limitations: the shared-memory ring relies on x86-64 store ordering (no fences in
CPython); on aarch64 a reader could in principle see a slot before its bytes.
Data the writer has not yet written when *it* is SIGKILLed (at most ``flush_s``
plus its backlog) is lost; ``fsync`` is off by default, so a power cut can lose
what the OS had not written yet.
"""

from .logger import CycleLogger
from .reader import LoggedRun, read_log
from .recover import RecoverReport, recover

__all__ = ["CycleLogger", "LoggedRun", "read_log", "RecoverReport", "recover"]
