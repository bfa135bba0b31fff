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

import json
import os
import pickle
import select
import signal
import struct
import sys
import time
from multiprocessing import resource_tracker, shared_memory

from . import codec
from .files import FileNamer, FileSet, WriterParams  # noqa: F401 - FileNamer, WriterParams: the logger's API
from .ring import STATUS_FULL_DROP, STATUS_FULL_STOP, Consumer
from .space import free_bytes

POLL_S = 0.002  # ring poll period: bounds latency from commit to encode, costs ~nothing when idle
SIGTERM_GRACE_S = 5.0


def _gap_event(lost: int, from_tick: int, to_tick: int, t: float) -> dict:
    return {"tick": from_tick, "t": t, "level": "warning", "kind": "log_gap",
            "reason": f"log ring full: {lost} ticks not logged ({from_tick}..{to_tick})",
            "data": {"lost": lost, "from_tick": from_tick, "to_tick": to_tick}}


def _drain(cons: Consumer, files: FileSet, last_t: list) -> bool:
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
        cons = Consumer(shm.buf, params.slots, params.ev_slots, len(params.state_rows))
        files = FileSet(params)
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
        except OSError as exc:  # ENOSPC despite the check (another process filled the disk): the file
            # ends at its last whole chunk, then the log_full event and the footer; control is told as
            # for a full disk (stop: its stop's ticks are not logged, there is no room left for them)
            cons.set_status(STATUS_FULL_STOP if params.on_full == "stop" else STATUS_FULL_DROP)
            files.end_after_write_error(_full_event(
                params, last_t[1], last_t[0], f"a write failed ({exc.strerror or exc}): the file ends at its last "
                f"whole chunk, the ticks after it are not logged"))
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


def _out_of_space(p: WriterParams, cons: Consumer, files: FileSet, last_t: list) -> list[str] | None:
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
