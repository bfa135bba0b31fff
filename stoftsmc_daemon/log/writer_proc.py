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

from . import codec
from .mcapfile import LogFile
from .ring import Consumer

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


@dataclass
class FileNamer:
    """File names of one run: ``fixed`` (the caller's exact path, no rotation) or ``directory/base-NNNN.mcap``.

    ``base`` is ``prefix-YYYYmmddTHHMMSSZ`` (UTC start) or the stem of a caller's path, so names sort in order.
    """

    directory: str
    base: str
    fixed: str | None = None

    def name(self, index: int) -> str:
        if self.fixed is not None:
            return self.fixed
        return os.path.join(self.directory, f"{self.base}-{index:04d}.mcap")

    def existing(self) -> list[str]:
        """The run's files present on disk, in order (used when the writer died before reporting them)."""
        if self.fixed is not None:
            return [self.fixed] if os.path.exists(self.fixed) else []
        return sorted(glob.glob(os.path.join(glob.escape(self.directory), glob.escape(self.base) + "-[0-9][0-9][0-9][0-9].mcap")))


class _Files:
    """The current file plus the rotation rule; a new file repeats the config and links to the previous one."""

    def __init__(self, p: WriterParams):
        self.p = p
        self.written: list[str] = []
        self.index = 0
        self.prev_last_tick: int | None = None
        self.cur: LogFile | None = None
        self.open_next()

    def open_next(self) -> None:
        if self.cur is not None:
            self.prev_last_tick = self.cur.last_tick if self.cur.last_tick is not None else self.prev_last_tick
            self.cur.close()
        self.index += 1
        msg = dict(self.p.config_msg, file_index=self.index, prev_last_tick=self.prev_last_tick)
        path = self.p.paths.name(self.index)
        self.cur = LogFile(path, msg, log_time_origin_ns=self.p.log_time_origin_ns, compression=self.p.compression)
        self.written.append(path)

    def add_cycles(self, rows, now_ns: int) -> None:
        """Write rows, rotating before the first row that crosses ``rotate_s`` (controller time)."""
        p = self.p
        while len(rows):
            cur = self.cur
            if p.rotate_s is not None:
                start_t = cur.first_t if cur.first_t is not None else float(rows["t"][0])
                past = rows["t"] >= start_t + p.rotate_s  # t increases, so the first True is the cut
                cut = int(past.argmax()) if past.any() else len(rows)
                if cut == 0 and cur.cycles:
                    self.open_next()
                    continue
            else:
                cut = len(rows)
            cur.add_cycles(rows[:cut], now_ns)
            rows = rows[cut:]
            if len(rows):
                self.open_next()

    def after_flush(self) -> None:
        """Size rotation is checked only at chunk boundaries, so files hold whole chunks."""
        if self.p.rotate_mb is not None and self.cur.size >= self.p.rotate_mb * 1e6 and self.cur.cycles:
            self.open_next()

    def close(self) -> list[str]:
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


def run(params: WriterParams, control) -> None:
    """Write until ``control`` (the parent's pipe, a binary file) gives "close" or end of file."""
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
    last_t = [float("nan")]
    last_flush = time.monotonic()
    dirty = False
    closing = False
    while not closing:
        # the poll timeout is the ring's polling period; the pipe wakes us at once for close/EOF
        if select.select([fd], [], [], POLL_S)[0]:
            os.read(fd, 64)  # b"close\n", or b"" when the parent died: finish either way
            closing = True
        if term_at and time.monotonic() - term_at[0] > SIGTERM_GRACE_S:
            closing = True
        dirty |= _drain(cons, files, last_t)
        now = time.monotonic()
        if dirty and now - last_flush >= params.flush_s:
            files.cur.flush(params.fsync)
            files.after_flush()
            last_flush, dirty = now, False
    _drain(cons, files, last_t)
    lost, a, b = cons.pending_lost()
    if lost:
        files.cur.add_event(_gap_event(lost, a, b, last_t[0]), time.time_ns())
    written = files.close()
    cons.release()
    shm.close()
    _say("done", written)


def main() -> None:
    """Entry point of ``python -m stoftsmc_daemon.log.writer_main``: params arrive pickled on stdin, then control."""
    stdin = sys.stdin.buffer
    (n,) = struct.unpack("<I", stdin.read(4))
    params = pickle.loads(stdin.read(n))
    run(params, stdin)
