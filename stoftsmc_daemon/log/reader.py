"""read_log: one file or a rotated series back into numpy arrays, for replay and metrics.

Errors are :class:`~stoftsmc_base.errors.LogFormatError` with one line naming the file.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from stoftsmc_base.errors import LogFormatError

from . import codec
from .block import decode_block
from .ros2 import decode_string_msg
from .scan import scan_file
from .schema import (
    BLOCK_SCHEMA_NAME,
    CYCLE_SCHEMA_NAME,
    DERIVED_FIELDS,
    FIELD_NAMES,
    READABLE_VERSIONS,
    RECORD_DTYPE,
    TOPIC_BLOCK,
    TOPIC_CONFIG,
    TOPIC_CYCLE,
    TOPIC_EVENTS,
)


@dataclass
class LoggedRun:
    """A run read back.

    config: the caller's config dict (as given to CycleLogger, JSON-normalised).
    cycles: field name -> array; joint fields (N, 6) float64, ``t`` (N,) float64, int fields (N,) int64.
    events: list of {tick, t, level, kind, reason[, data]} in file order (``log_gap`` ones included).
    files: the files read, in order. meta: the first file's config message without ``config``
    (``meta['resume']``: the controller state replay starts from, None for a run's first file).
    truncated: files that ended early (only with ``allow_truncated=True``).
    level: ``full`` or ``compact``. In a compact log ``s``, ``z2``, ``z3`` and ``tau_cmd`` are NaN
    until :func:`stoftsmc_daemon.log_rerun.complete` re-runs the law (``e1``, ``e2`` are rebuilt here: differences
    of stored fields); ``views`` then holds the full records logged beside the blocks (or None).
    resumes: (index of the file's first row, its ``resume``) for every file after the first.
    """

    config: dict
    cycles: dict[str, np.ndarray]
    events: list[dict]
    files: list[str]
    meta: dict = field(default_factory=dict)
    truncated: list[str] = field(default_factory=list)
    level: str = "full"
    views: dict | None = None
    resumes: list = field(default_factory=list)
    derived: bool = True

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
    views: np.ndarray | None = None


def _json_payload(payload: bytes, cdr: bool, path: str) -> dict:
    """A config or event message: JSON text in a CDR std_msgs/msg/String (ros2 profile) or plain JSON (older logs)."""
    try:
        return codec.json_loads(decode_string_msg(payload).encode() if cdr else payload)
    except ValueError as exc:
        raise LogFormatError(f"{path}: unreadable config or event message ({exc})") from None


def _read_one(path: str, allow_truncated: bool) -> _File:
    name = os.path.basename(path)
    sc = scan_file(path)
    topic_of = {cid: ch[0] for cid, ch in sc.channels.items()}
    cfg_ids = {c for c, t in topic_of.items() if t == TOPIC_CONFIG}
    cyc_ids = {c for c, t in topic_of.items() if t == TOPIC_CYCLE}
    blk_ids = {c for c, t in topic_of.items() if t == TOPIC_BLOCK}
    ev_ids = {c for c, t in topic_of.items() if t == TOPIC_EVENTS}
    cfg = next((m[4] for m in sc.messages if m[0] in cfg_ids), None)
    if cfg is None:
        if not sc.complete:
            raise LogFormatError(f"{path}: truncated MCAP before its {TOPIC_CONFIG} message; nothing to recover")
        raise LogFormatError(f"{path}: no {TOPIC_CONFIG} message (not a stoftsmc log?)")
    cfg_enc = {sc.channels[c][2] for c in cfg_ids}
    meta = _json_payload(cfg, "cdr" in cfg_enc, path)
    version = meta.get("schema_version")
    if version not in READABLE_VERSIONS:
        raise LogFormatError(f"{path}: log schema version {version}, this stoftsmc reads versions "
                             f"{', '.join(map(str, READABLE_VERSIONS))}")
    for cid in cyc_ids:
        schema = sc.schemas.get(sc.channels[cid][1], ("?",))[0]
        if schema != CYCLE_SCHEMA_NAME or sc.channels[cid][2] != "cdr":
            raise LogFormatError(f"{path}: {TOPIC_CYCLE} has schema {schema!r}, expected {CYCLE_SCHEMA_NAME!r} in cdr")
    compact = meta.get("level", "full") == "compact"
    for cid in blk_ids:
        schema = sc.schemas.get(sc.channels[cid][1], ("?",))[0]
        if schema != BLOCK_SCHEMA_NAME or sc.channels[cid][2] != "cdr":
            raise LogFormatError(f"{path}: {TOPIC_BLOCK} has schema {schema!r}, expected {BLOCK_SCHEMA_NAME!r} in cdr")
    try:
        cyc = codec.decode_cycles([m[4] for m in sc.messages if m[0] in cyc_ids], version)
    except ValueError as exc:
        raise LogFormatError(f"{path}: {TOPIC_CYCLE}: {exc}") from None
    views = None
    if compact:
        views = cyc
        try:
            blocks = [decode_block(m[4], version) for m in sc.messages if m[0] in blk_ids]
        except ValueError as exc:
            raise LogFormatError(f"{path}: {TOPIC_BLOCK}: {exc}") from None
        rows = np.concatenate(blocks) if blocks else np.zeros(0, RECORD_DTYPE)
        rows["e1"] = rows["q_ref"] - rows["q"]   # the law's own differences (eq. 6), bit for bit
        rows["e2"] = rows["v_ref"] - rows["v"]
    else:
        rows = cyc
    if not sc.complete and not allow_truncated:
        last = f", readable up to tick {int(rows['tick'][-1])}" if len(rows) else ""
        raise LogFormatError(f"{path}: truncated MCAP ({sc.stop or 'no footer'}{last}); "
                             f"run `stoftsmc log-recover {name} FIXED.mcap` or read with allow_truncated=True")
    ev_cdr = "cdr" in {sc.channels[c][2] for c in ev_ids}
    events = [_json_payload(m[4], ev_cdr, path) for m in sc.messages if m[0] in ev_ids]
    return _File(path, meta, rows, events, not sc.complete, views)


def expand_paths(paths) -> list[str]:
    """Files named, folders expanded to their ``*.mcap`` files; sorted by name (= time for rotated series)."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out = []
    for p in paths:
        p = os.fspath(p)
        if os.path.isdir(p):
            found = sorted(os.path.join(p, n) for n in os.listdir(p) if n.endswith(".mcap"))
            if not found:
                raise LogFormatError(f"{p}: folder holds no .mcap files")
            out += found
        else:
            out.append(p)
    return sorted(out, key=lambda p: os.path.basename(p))


def read_log(paths, *, allow_truncated: bool = False, t_range: tuple | None = None) -> LoggedRun:
    """Read one log file, a rotated series or a folder (any order; sorted by name) as one run.

    paths: a path or a list of paths; a folder means its ``*.mcap`` files, which must be one run.
    Checks that the files belong to one run, are consecutive
    (``file_index``, and each file's first config names the previous file's last tick) and that
    ticks strictly increase (no duplicates). Ticks may jump inside a file: the loop skips overrun
    ticks and a full ring drops records (then a ``log_gap`` event says which). The series may start
    at any file (retention deletes the oldest): each later file carries the state replay starts from.
    t_range: (t_from, t_to) in s of controller time, either None: only the files holding ticks in that
    range are kept (whole files, so replay can start at the first one).
    allow_truncated: read what is readable of files whose writer died instead of raising.
    """
    paths = expand_paths(paths)
    if not paths:
        raise LogFormatError("no log files given")
    files = [_read_one(p, allow_truncated) for p in paths]
    runs = {}
    for f in files:
        runs.setdefault(f.meta.get("run_id"), f.path)
    if len(runs) > 1:
        raise LogFormatError(f"{len(runs)} runs given (first files: {', '.join(os.path.basename(p) for p in runs.values())}); "
                             "name the files of one run")
    files.sort(key=lambda f: (f.meta.get("file_index") if isinstance(f.meta.get("file_index"), int) else 0))
    if t_range is not None:
        lo, hi = (-np.inf if t_range[0] is None else t_range[0]), (np.inf if t_range[1] is None else t_range[1])
        files = [f for f in files if len(f.rows) and f.rows["t"][-1] >= lo and f.rows["t"][0] <= hi]
        if not files:
            raise LogFormatError(f"{paths[0]}: no ticks between t = {lo:g} s and {hi:g} s")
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
    level = first.meta.get("level", "full")
    if any(f.meta.get("level", "full") != level for f in files):
        raise LogFormatError(f"{paths[0]}: the files mix log levels")
    views = None
    if level == "compact":
        vrows = [f.views for f in files if f.views is not None and len(f.views)]
        if vrows:
            v = np.concatenate(vrows)
            views = {name: np.ascontiguousarray(v[name]) for name in FIELD_NAMES}
    starts = np.cumsum([0] + [len(f.rows) for f in files])[:-1]
    resumes = [(int(i), f.meta["resume"]) for i, f in zip(starts[1:], files[1:]) if f.meta.get("resume")]
    return LoggedRun(config=first.meta.get("config", {}), cycles=cycles, events=[e for f in files for e in f.events],
                     files=[f.path for f in files], meta=meta, truncated=[f.path for f in files if f.truncated],
                     level=level, views=views, resumes=resumes, derived=level == "full")


def stored_fields(run: LoggedRun) -> tuple[str, ...]:
    """The cycle fields the log itself holds on every tick (not re-derived)."""
    if run.level == "full":
        return FIELD_NAMES
    return tuple(n for n in FIELD_NAMES if n not in DERIVED_FIELDS)
