"""The file set one writer produces: parameters, names, and the rotation, retention and free-space rules.

Used by the writer process (:mod:`.writer_proc`) and, after a writer died, by the tick
process's salvage (:mod:`.salvage`), so both write files the same way.
"""

from __future__ import annotations

import glob
import os
import time
from dataclasses import dataclass

import numpy as np

from . import codec
from .mcapfile import LogFile
from .schema import FLAG_FAULT
from .space import free_bytes, prune


@dataclass
class WriterParams:
    """Everything the writer process needs (picklable)."""

    shm_name: str
    slots: int
    ev_slots: int
    paths: FileNamer
    config_msg: dict
    log_time_origin_ns: int
    rotate_mb: float | None
    rotate_s: float | None
    flush_s: float
    fsync: bool
    compression: str
    level: str = "full"
    view_hz: float = 0.0
    max_total_mb: float | None = None
    max_age_s: float | None = None
    min_free_mb: float = 0.0
    on_full: str = "stop"
    resume: dict | None = None  # the first file's resume state (an export of a series that starts late)
    first_index: int = 1        # file_index of the first file (a salvage file continues a dead writer's series)
    state_rows: tuple[str, ...] = ()  # the names of the rows of the ring rows' state block, in order


@dataclass
class FileNamer:
    """File names of one run: ``directory/base-NNNN.mcap``, or with ``fixed`` (the caller's exact path) that
    path for the first file and ``directory/base-NNNN.mcap`` (N >= 2) for later ones.

    ``base`` is ``prefix-YYYYmmddTHHMMSSZ`` (UTC start) or the stem of a caller's path, so names sort in order.
    ``prefix``: what every run's files in the folder start with (retention looks at ``prefix-*.mcap``).
    """

    directory: str
    base: str
    fixed: str | None = None
    prefix: str | None = None

    def name(self, index: int) -> str:
        if self.fixed is not None and index == 1:
            return self.fixed
        return os.path.join(self.directory, f"{self.base}-{index:04d}.mcap")

    def existing(self) -> list[str]:
        """The run's files present on disk, in order (used when the writer died before reporting them)."""
        first = [self.fixed] if self.fixed is not None and os.path.exists(self.fixed) else []
        return first + sorted(glob.glob(os.path.join(glob.escape(self.directory), glob.escape(self.base) + "-[0-9][0-9][0-9][0-9].mcap")))

    def retention_globs(self) -> list[str]:
        """What retention counts and may delete: ``prefix-*.mcap`` in the folder (every run's), and ``fixed``."""
        pats = [os.path.join(glob.escape(self.directory), glob.escape(self.prefix or self.base) + "-*.mcap")]
        return pats + ([glob.escape(self.fixed)] if self.fixed is not None else [])


def resume_of(row, names: tuple[str, ...]) -> dict:
    """The ``resume`` entry for the file after ``row`` (a :func:`.schema.ring_dtype` row): the caller's
    state block after it, each row under its name."""
    return {"after_tick": int(row["tick"]), "steps": int(row["ctrl_steps"]),
            "state": dict(zip(names, row["ctrl_state"].tolist()))}


class FileSet:
    """The current file plus the rotation, retention and free-space rules.

    A new file repeats the config, names the previous file's last tick and carries the
    controller state after it (``resume``), so replay can start at any file. The compact
    level buffers rows and writes them as one block per chunk (at :meth:`flush`).
    """

    def __init__(self, p: WriterParams):
        self.p = p
        self.compact = p.level == "compact"
        self.written: list[str] = []
        self.deleted: list[str] = []
        self.index = p.first_index - 1
        self.prev_last_tick: int | None = None
        self.last_row = None          # the newest row written: its controller state resumes the next file
        self.pending: list = []       # compact: rows of the open block
        self.view_slot = None         # compact: floor(t * view_hz) of the last view written
        self.cur: LogFile | None = None
        self.chunk_est = 64 * 1024    # bytes the next chunk may take (grows with what chunks took)
        self.open_next()

    def _resume(self) -> dict | None:
        return self.p.resume if self.last_row is None else resume_of(self.last_row, self.p.state_rows)

    def open_next(self) -> None:
        if self.cur is not None:
            self._write_block()
            self.prev_last_tick = self.cur.last_tick if self.cur.last_tick is not None else self.prev_last_tick
            self.cur.close()
        self.index += 1
        msg = dict(self.p.config_msg, file_index=self.index, prev_last_tick=self.prev_last_tick,
                   level=self.p.level, resume=self._resume())
        path = self.p.paths.name(self.index)
        self.cur = LogFile(path, msg, log_time_origin_ns=self.p.log_time_origin_ns, compression=self.p.compression,
                           compact=self.compact)
        self.written.append(path)
        self.view_slot = None
        if self.index > self.p.first_index:
            self.deleted += prune(self.p.paths.retention_globs(), path, self.p.max_total_mb, self.p.max_age_s)

    def add_cycles(self, rows, now_ns: int) -> None:
        """Write rows, rotating before the first row that crosses ``rotate_s`` (controller time)."""
        p = self.p
        while len(rows):
            cur = self.cur
            if p.rotate_s is not None:
                start_t = cur.first_t if cur.first_t is not None else float(rows["t"][0])
                if self.pending and cur.first_t is None:
                    start_t = float(self.pending[0]["t"][0])
                past = rows["t"] >= start_t + p.rotate_s  # t increases, so the first True is the cut
                cut = int(past.argmax()) if past.any() else len(rows)
                if cut == 0 and (cur.cycles or self.pending):
                    self.open_next()
                    continue
            else:
                cut = len(rows)
            self._add(rows[:cut], now_ns)
            rows = rows[cut:]
            if len(rows):
                self.open_next()

    def _add(self, rows, now_ns: int) -> None:
        if not len(rows):
            return
        pick = None
        if self.p.view_hz > 0:  # the view ticks: full records (compact) and /joint_states (both levels)
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite t: never a view slot change
                slot = np.floor(rows["t"] * self.p.view_hz)
            prev = np.concatenate(([np.nan if self.view_slot is None else self.view_slot], slot[:-1]))
            pick = (slot != prev) | ((rows["flags"] & FLAG_FAULT) != 0)
            self.view_slot = float(slot[-1])
        if self.compact:
            self.pending.append(rows)
            if pick is not None and pick.any():
                self.cur.add_views(rows[pick], now_ns)
        else:
            self.cur.add_cycles(rows, now_ns)
        if pick is not None and pick.any():
            self.cur.add_joint_states(rows[pick], now_ns)
        self.last_row = rows[-1].copy()

    def _write_block(self) -> None:
        if self.pending:
            rows = np.concatenate(self.pending)
            self.pending = []
            self.cur.add_block(codec.record_rows(rows), time.time_ns())

    def has_room(self) -> bool:
        """False when writing the next chunk could take the folder below ``min_free_mb``."""
        free = free_bytes(self.p.paths.directory)
        return free - self.chunk_est >= self.p.min_free_mb * 1e6

    def flush(self) -> None:
        """Close the chunk (the compact block first); size rotation is checked only here, so files hold whole chunks."""
        before = self.cur.size
        self._write_block()
        self.cur.flush(self.p.fsync)
        self.chunk_est = max(self.chunk_est, 4 * (self.cur.size - before))
        if self.p.rotate_mb is not None and self.cur.size >= self.p.rotate_mb * 1e6 and self.cur.cycles:
            self.open_next()

    def close(self) -> list[str]:
        self._write_block()
        self.cur.close()
        return self.written

    def end_after_write_error(self, event: dict) -> bool:
        """A write failed (ENOSPC): the open file ends at its last whole chunk with ``event``; no more writing."""
        self.pending = []
        return self.cur.end_after_write_error(event, time.time_ns())
