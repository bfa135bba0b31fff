"""Run logs: one MCAP per run (or a rotated series), written off the 1 kHz loop, read back for replay.

Public API::

    CycleLogger(path_or_dir, config, *, level="full", rotate_mb=None, rotate_s=None, prefix="run",
                max_total_mb=None, max_age_s=None, min_free_mb=0, on_full="stop", state_rows=(), ...)
        .start() / .record / .ctrl_state / .commit() / .event(level, kind, reason, tick=None)
        / .health(now_ns) / .close() -> list[str]
    read_log(paths_or_folder, *, allow_truncated=False, t_range=None) -> LoggedRun(.config, .cycles, ...)
    derive.complete(run, controller) / derive.rerun(...)   (compact logs: the derived fields)
    recover(src, dst) -> RecoverReport

Profile ``ros2``, every channel CDR (:mod:`.ros2`): ``/stoftsmc/cycle`` (full records),
``/stoftsmc/block`` (compact level), ``/stoftsmc/config``, ``/stoftsmc/events``, ``/rosout``,
``/joint_states``. Field table, units and flag bits: :mod:`.schema`; the ``log:`` config
section: :mod:`.log_config`. The run description (``config``) and the state block (``state_rows``:
the names of the caller's per-joint rows, which each rotated file's ``resume`` carries by name)
are the caller's; the package stores them without interpreting them.

Limitations: the shared-memory ring relies on x86-64 store ordering (no fences in
CPython); on aarch64 a reader could in principle see a slot before its bytes.
Data the writer has not yet written when *it* is SIGKILLed (at most ``flush_s``
plus its backlog) is lost; ``fsync`` is off by default, so a power cut can lose
what the OS had not written yet.
"""

__all__ = ["CycleLogger", "LoggedRun", "RecoverReport", "read_log", "recover"]
_WHERE = {"CycleLogger": "logger", "LoggedRun": "reader", "read_log": "reader", "RecoverReport": "recover",
          "recover": "recover"}


def __getattr__(name: str):
    # Lazy: the config loader imports log.log_config, which must not pull in mcap and the writer.
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
