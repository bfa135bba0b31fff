"""read_log: one file or a rotated series back into numpy arrays, for replay and metrics.

Errors are :class:`~stoftsmc_daemon.errors.LogFormatError` with one line naming the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import LogFormatError
from . import codec
from .scan import scan_file
from .schema import CYCLE_SCHEMA_NAME, FIELD_NAMES, SCHEMA_VERSION, TOPIC_CONFIG, TOPIC_CYCLE, TOPIC_EVENTS


@dataclass
class LoggedRun:
    """A run read back.

    config: the caller's config dict (as given to CycleLogger, JSON-normalised).
    cycles: field name -> array; joint fields (N, 6) float64, ``t`` (N,) float64, int fields (N,) int64.
    events: list of {tick, t, level, kind, reason[, data]} in file order (``log_gap`` ones included).
    files: the files read, in order. meta: the first file's config message without ``config``.
    truncated: files that ended early (only with ``allow_truncated=True``).
    """

    config: dict
    cycles: dict[str, np.ndarray]
    events: list[dict]
    files: list[str]
    meta: dict = field(default_factory=dict)
    truncated: list[str] = field(default_factory=list)

    @property
    def n(self) -> int:
        """Number of ticks logged."""
        return len(self.cycles["tick"])


@dataclass
class _File:
    path: str
    meta: dict
    rows: np.ndarray
    events: list
    truncated: bool


def _read_one(path: str, allow_truncated: bool) -> _File:
    name = os.path.basename(path)
    sc = scan_file(path)
    topic_of = {cid: ch[0] for cid, ch in sc.channels.items()}
    cfg_ids = {c for c, t in topic_of.items() if t == TOPIC_CONFIG}
    cyc_ids = {c for c, t in topic_of.items() if t == TOPIC_CYCLE}
    ev_ids = {c for c, t in topic_of.items() if t == TOPIC_EVENTS}
    cfg = next((m[4] for m in sc.messages if m[0] in cfg_ids), None)
    if cfg is None:
        if not sc.complete:
            raise LogFormatError(f"{path}: truncated MCAP before its {TOPIC_CONFIG} message; nothing to recover")
        raise LogFormatError(f"{path}: no {TOPIC_CONFIG} message (not a stoftsmc log?)")
    meta = codec.json_loads(cfg)
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise LogFormatError(f"{path}: log schema version {version}, this stoftsmc reads version {SCHEMA_VERSION}")
    for cid in cyc_ids:
        schema = sc.schemas.get(sc.channels[cid][1], ("?",))[0]
        if schema != CYCLE_SCHEMA_NAME or sc.channels[cid][2] != "cdr":
            raise LogFormatError(f"{path}: {TOPIC_CYCLE} has schema {schema!r}, expected {CYCLE_SCHEMA_NAME!r} in cdr")
    try:
        rows = codec.decode_cycles([m[4] for m in sc.messages if m[0] in cyc_ids])
    except ValueError as exc:
        raise LogFormatError(f"{path}: {TOPIC_CYCLE}: {exc}") from None
    if not sc.complete and not allow_truncated:
        last = f", readable up to tick {int(rows['tick'][-1])}" if len(rows) else ""
        raise LogFormatError(f"{path}: truncated MCAP ({sc.stop or 'no footer'}{last}); "
                             f"run `stoftsmc log-recover {name} FIXED.mcap` or read with allow_truncated=True")
    events = [codec.json_loads(m[4]) for m in sc.messages if m[0] in ev_ids]
    return _File(path, meta, rows, events, not sc.complete)


def read_log(paths, *, allow_truncated: bool = False) -> LoggedRun:
    """Read one log file or a rotated series (any order; sorted by name) as one run.

    paths: a path or a list of paths. Checks that the files belong to one run, are consecutive
    (``file_index``, and each file's first config names the previous file's last tick) and that
    ticks strictly increase (no duplicates). Ticks may jump inside a file: the loop skips overrun
    ticks and a full ring drops records (then a ``log_gap`` event says which).
    allow_truncated: read what is readable of files whose writer died instead of raising.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = sorted((os.fspath(p) for p in paths), key=lambda p: os.path.basename(p))
    if not paths:
        raise LogFormatError("no log files given")
    files = [_read_one(p, allow_truncated) for p in paths]
    first = files[0]
    for prev, cur in zip(files, files[1:]):
        if cur.meta.get("run_id") != first.meta.get("run_id"):
            raise LogFormatError(f"{cur.path}: belongs to another run than {first.path}")
        if cur.meta.get("file_index") != prev.meta.get("file_index", 0) + 1:
            raise LogFormatError(f"{cur.path}: file {cur.meta.get('file_index')} follows file "
                                 f"{prev.meta.get('file_index')} ({prev.path}); a file of the series is missing")
        last = int(prev.rows["tick"][-1]) if len(prev.rows) else None
        if not prev.truncated and cur.meta.get("prev_last_tick") != last:
            raise LogFormatError(f"{cur.path}: continues after tick {cur.meta.get('prev_last_tick')}, "
                                 f"but {prev.path} ends at tick {last}")
    rows = np.concatenate([f.rows for f in files]) if len(files) > 1 else first.rows
    if not len(rows):
        raise LogFormatError(f"{first.path}: no {TOPIC_CYCLE} messages")
    bad = np.flatnonzero(np.diff(rows["tick"]) <= 0)
    if len(bad):
        i = int(bad[0])
        raise LogFormatError(f"{paths[0]}: tick {int(rows['tick'][i + 1])} follows tick {int(rows['tick'][i])} "
                             "(duplicate or out of order)")
    cycles = {name: np.ascontiguousarray(rows[name]) for name in FIELD_NAMES}
    meta = {k: v for k, v in first.meta.items() if k != "config"}
    return LoggedRun(config=first.meta.get("config", {}), cycles=cycles, events=[e for f in files for e in f.events],
                     files=[f.path for f in files], meta=meta, truncated=[f.path for f in files if f.truncated])
