"""The writer process: drains the shared-memory ring into MCAP files, rotates them, closes chunks by time.

Started by :class:`~.logger.CycleLogger` as ``python -m stoftsmc_daemon.log.writer_main``
(a plain subprocess, not multiprocessing, so the caller's ``__main__`` is never
re-imported). stdin carries the pickled :class:`WriterParams`, then ``close``;
stdout answers JSON lines ``["ready", path]`` or ``["error", line]``, then
``["done", files]``. End of file on stdin means the parent died: the writer drains
what is in the ring and finishes the file cleanly. SIGINT is ignored (a Ctrl-C
reaches the whole process group; the parent decides when logging ends) and
SIGTERM starts a short grace period for the parent to close, then finishes.
"""

from __future__ import annotations

import glob
import json
import os
import pickle
import select
import signal
import struct
import sys
import time
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory

import numpy as np

from . import codec
from .mcapfile import LogFile
from .ring import STATUS_FULL_DROP, STATUS_FULL_STOP, Consumer
from .schema import FLAG_FAULT
from .space import free_bytes, prune

POLL_S = 0.002  # ring poll period: bounds latency from commit to encode, costs ~nothing when idle
SIGTERM_GRACE_S = 5.0


@dataclass
class WriterParams:
    """Everything the writer process needs (picklable)."""

    shm_name: str
    slots: int
    ev_slots: int
    paths: "FileNamer"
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


def resume_of(row) -> dict:
    """The ``resume`` entry for the file after ``row`` (a RING_DTYPE row): the controller state after it."""
    return {"after_tick": int(row["tick"]), "steps": int(row["ctrl_steps"]), "state": row["ctrl_state"].tolist()}


class _Files:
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
        return self.p.resume if self.last_row is None else resume_of(self.last_row)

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


def _gap_event(lost: int, from_tick: int, to_tick: int, t: float) -> dict:
    return {"tick": from_tick, "t": t, "level": "warning", "kind": "log_gap",
            "reason": f"log ring full: {lost} ticks not logged ({from_tick}..{to_tick})",
            "data": {"lost": lost, "from_tick": from_tick, "to_tick": to_tick}}


def _drain(cons: Consumer, files: _Files, last_t: list) -> bool:
    """Move everything published in the ring to the file. True if anything was written."""
    now = time.time_ns()
    wrote = False
    for payload in cons.take_events():
        files.cur.add_event(codec.json_loads(payload), now)
        wrote = True
    slots = cons.take_cycles()
    if len(slots):
        lost_at = (slots["lost"] > 0).nonzero()[0]
        start = 0
        for i in lost_at.tolist():  # a gap event sits in order between the records around it
            files.add_cycles(slots["rec"][start:i], now)
            s = slots[i]
            files.cur.add_event(_gap_event(int(s["lost"]), int(s["from_tick"]), int(s["to_tick"]),
                                           float(s["rec"]["t"])), now)
            start = i
        files.add_cycles(slots["rec"][start:], now)
        last_t[0] = float(slots["rec"]["t"][-1])
        last_t[1] = int(slots["rec"]["tick"][-1])
        wrote = True
    return wrote


def _attach(name: str) -> shared_memory.SharedMemory:
    """Open the parent's block without letting this process's resource tracker unlink it at exit."""
    try:
        return shared_memory.SharedMemory(name=name, track=False)  # Python >= 3.13
    except TypeError:
        shm = shared_memory.SharedMemory(name=name)
        resource_tracker.unregister(shm._name, "shared_memory")  # the parent owns (and unlinks) it
        return shm


def _say(kind: str, value) -> None:
    """One JSON line to the parent on stdout."""
    try:
        sys.stdout.write(json.dumps([kind, value]) + "\n")
        sys.stdout.flush()
    except (BrokenPipeError, OSError):
        pass  # the parent is gone; the file is finished regardless


def _full_event(p: WriterParams, tick: int, t: float, why: str) -> dict:
    then = "controlled stop requested" if p.on_full == "stop" else "control goes on, logging stops here"
    return {"tick": tick, "t": t, "level": "error", "kind": "log_full",
            "reason": f"log folder {p.paths.directory}: {why}; log.on_full={p.on_full}: {then}",
            "data": {"on_full": p.on_full, "min_free_mb": p.min_free_mb}}


def _discard(cons: Consumer) -> None:
    cons.take_events()
    cons.take_cycles()


def run(params: WriterParams, control) -> None:
    """Write until ``control`` (the parent's pipe, a binary file) gives "close" or end of file.

    Out of space (``min_free_mb`` would be crossed by the next chunk): with ``on_full=stop`` the
    writer sets STATUS_FULL_STOP for the tick to see and goes on writing (the stop is short and the
    ``min_free_mb`` reserve is what it uses) until the next chunk could fail, then closes the file;
    with ``drop`` it writes a ``log_full`` event, closes the file at once and sets STATUS_FULL_DROP.
    Either way every tick taken before the file closed is in it, and the file is complete.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    term_at: list[float] = []
    signal.signal(signal.SIGTERM, lambda *_: term_at.append(time.monotonic()))
    try:
        shm = _attach(params.shm_name)
        cons = Consumer(shm.buf, params.slots, params.ev_slots)
        files = _Files(params)
    except OSError as exc:
        _say("error", f"{exc.filename or params.paths.name(1)}: cannot create log file: {exc.strerror}")
        return
    _say("ready", files.written[0])
    fd = control.fileno()
    last_t = [float("nan"), -1]
    last_flush = time.monotonic()
    dirty = False
    closing = False
    written: list[str] | None = None  # set once the files are closed early (out of space)
    while not closing:
        cons.beat(time.monotonic_ns())
        # the poll timeout is the ring's polling period; the pipe wakes us at once for close/EOF
        if select.select([fd], [], [], POLL_S)[0]:
            os.read(fd, 64)  # b"close\n", or b"" when the parent died: finish either way
            closing = True
        if term_at and time.monotonic() - term_at[0] > SIGTERM_GRACE_S:
            closing = True
        if written is not None:
            _discard(cons)
            continue
        try:
            dirty |= _drain(cons, files, last_t)
            now = time.monotonic()
            if dirty and now - last_flush >= params.flush_s:
                if not files.has_room():
                    written = _out_of_space(params, cons, files, last_t)
                    if written is not None:
                        continue
                files.flush()
                last_flush, dirty = now, False
        except OSError:  # ENOSPC despite the check (another process filled the disk): the file
            # ends at its last whole chunk (log-recover completes it); control is told as for a full disk
            cons.set_status(STATUS_FULL_STOP if params.on_full == "stop" else STATUS_FULL_DROP)
            written = files.written
    if written is None:
        _drain(cons, files, last_t)
        lost, a, b = cons.pending_lost()
        if lost:
            files.cur.add_event(_gap_event(lost, a, b, last_t[0]), time.time_ns())
        written = files.close()
    cons.release()
    shm.close()
    _say("done", written)


def _out_of_space(p: WriterParams, cons: Consumer, files: _Files, last_t: list) -> list[str] | None:
    """Apply ``on_full``; the list of files when they are now closed, else None (go on writing)."""
    if p.on_full == "stop" and cons.status() != STATUS_FULL_STOP:  # first time: ask for the stop, keep writing
        files.cur.add_event(_full_event(p, last_t[1], last_t[0], f"less than {p.min_free_mb:g} MB would stay free"),
                            time.time_ns())
        cons.set_status(STATUS_FULL_STOP)
        return None
    if p.on_full == "stop" and free_bytes(p.paths.directory) > 2 * files.chunk_est:
        return None  # the reserve still holds the next chunk with room to spare
    if p.on_full == "drop":
        files.cur.add_event(_full_event(p, last_t[1], last_t[0], f"less than {p.min_free_mb:g} MB would stay free"),
                            time.time_ns())
        cons.set_status(STATUS_FULL_DROP)
    return files.close()


def main() -> None:
    """Entry point of ``python -m stoftsmc_daemon.log.writer_main``: params arrive pickled on stdin, then control."""
    stdin = sys.stdin.buffer
    (n,) = struct.unpack("<I", stdin.read(4))
    params = pickle.loads(stdin.read(n))
    run(params, stdin)
