"""CycleLogger: the tick's side of logging. The 1 kHz loop fills ``record`` and calls ``commit()``.

``commit()`` copies the ring row (the 816-byte record and the caller's state block) into a
shared-memory ring and returns;
a separate writer process (:mod:`.writer_proc`) encodes, compresses and writes.
A process rather than a thread because a busy writer thread would hold the GIL
for up to ``sys.getswitchinterval()`` (5 ms) at a time, i.e. several ticks.
"""

from __future__ import annotations

import json
import os
import pickle
import secrets
import select
import struct
import subprocess
import sys
import threading
import time
from datetime import datetime, timezone
from multiprocessing import shared_memory

import numpy as np

from stoftsmc_base.errors import InputError, RuntimeFault

from . import codec, ring
from .ring import STATUS_FULL_DROP, STATUS_FULL_STOP, STATUS_OK
from .salvage import salvage
from .schema import EVENT_LEVELS, SCHEMA_VERSION, record_view_dtype, ring_dtype
from .space import check_start
from .writer_proc import FileNamer, WriterParams

LEVELS = ("full", "compact")
STATUS_WRITER_DEAD = 3
#: health() results after which the daemon makes a controlled stop
STOP_STATUSES = (STATUS_FULL_STOP, STATUS_WRITER_DEAD)
#: a writer whose heartbeat is older than this is checked for life (one waitpid); dead = detected
DEAD_AFTER_NS = 500_000_000

_START_TIMEOUT_S = 60.0   # spawn imports numpy + mcap; a loaded 2-core box can take seconds
_CLOSE_TIMEOUT_S = 60.0


class CycleLogger:
    """Log one run to MCAP: ``/stoftsmc/config`` once per file, ``/stoftsmc/cycle`` per tick, ``/stoftsmc/events``.

    path_or_dir: a ``.mcap`` path (the first file; later files of a rotated series are its stem
        plus ``-NNNN``, N >= 2), or a directory (files ``{prefix}-{UTC start}-NNNN.mcap``, which sort by time).
    config: the fully resolved run description (config, versions, URDF path + sha256, seed...),
        JSON-storable (numpy arrays and paths are converted; non-finite floats become strings).
    rotate_mb: start a new file once the current one reaches this many MB (checked per chunk).
    rotate_s: start a new file when controller time ``t`` has advanced this many s in it.
    ring_slots: records the ring holds (default 8192, ~8 s at 1 kHz; 8.8 MB with a 5-row state block,
        10 MB with 8).
    drop_when_full: True (real time): a full ring drops the record, counts it and the writer logs a
        ``log_gap`` event. False (offline sims running faster than real time): commit() waits for room.
    flush_s: chunk closing period in s; a SIGKILLed writer loses at most about this much.
    level: ``full`` (every field on ``/stoftsmc/cycle`` each tick) or ``compact`` (``/stoftsmc/block``:
        the stored fields losslessly, plus full records at ``view_hz`` on ``/stoftsmc/cycle``).
    max_total_mb, max_age_s: retention after each rotation (see :mod:`.space`).
    min_free_mb, on_full: free-space reserve and policy (see :meth:`health`).
    state_rows: the names of the caller's state block, one per-joint row each, which the tick fills
        into :attr:`ctrl_state` (with :attr:`ctrl_steps`) after each tick; each rotated file's
        ``resume`` carries the block after the previous file's last tick, row by row under these
        names, so replay can start at any file. The log does not interpret them.
    resume: the state before the first record (a ``resume`` entry), for copies of a series.
    fsync: also fsync at each chunk (survives power loss, costs disk latency in the writer).

    Real-time use: ``start()`` before the loop; per tick write fields of ``record`` (shape (1,),
    dtype :data:`~.schema.RECORD_DTYPE`; e.g. ``rec['q'][0] = q``) then ``commit()``.
    Only :meth:`commit` is real-time; everything else may block.
    """

    def __init__(self, path_or_dir: str | os.PathLike, config: dict, *, rotate_mb: float | None = None,
                 rotate_s: float | None = None, prefix: str = "run", ring_slots: int = 8192,
                 event_slots: int = 256, drop_when_full: bool = True, flush_s: float = 0.25,
                 fsync: bool = False, compression: str = "zstd", level: str = "full", view_hz: float = 10.0,
                 max_total_mb: float | None = None, max_age_s: float | None = None, min_free_mb: float = 0.0,
                 on_full: str = "stop", resume: dict | None = None, state_rows: tuple[str, ...] = ()):
        for name, val in (("rotate_mb", rotate_mb), ("rotate_s", rotate_s), ("max_total_mb", max_total_mb),
                          ("max_age_s", max_age_s)):
            if val is not None and not val > 0:
                raise InputError(f"{name}: expected a positive number or None, got {val!r}")
        if ring_slots < 2:
            raise InputError(f"ring_slots: expected >= 2, got {ring_slots}")
        if event_slots < 1:
            raise InputError(f"event_slots: expected >= 1, got {event_slots}")
        if level not in LEVELS:
            raise InputError(f"level: expected one of {', '.join(LEVELS)}, got {level!r}")
        if on_full not in ("stop", "drop"):
            raise InputError(f"on_full: expected stop or drop, got {on_full!r}")
        state_rows = tuple(state_rows)
        if not all(isinstance(n, str) and n for n in state_rows) or len(set(state_rows)) != len(state_rows):
            raise InputError(f"state_rows: expected distinct non-empty names, got {list(state_rows)!r}")
        codec.json_dumps(config)  # fail here, in the caller, if the config cannot be stored
        self.state_rows = state_rows
        ring_row = ring_dtype(len(state_rows))
        self._row = np.zeros(1, ring_row)
        #: the cycle fields the tick fills (RECORD_DTYPE names, inside the ring row)
        self.record = self._row.view(record_view_dtype(ring_row))
        self.record["d_true"] = np.nan  # absent unless a simulator fills it
        self.record["q_true"] = np.nan
        self.record["q_motor"] = np.nan
        #: (len(state_rows), 6): the caller's state block after the tick; lets replay start at any file
        self.ctrl_state = self._row["ctrl_state"][0]
        self.ctrl_steps = self._row["ctrl_steps"]  # (1,) int64: the controller's step count after the tick
        self._rec_bytes = memoryview(self._row.view(np.uint8))
        self._config = config
        self._opts = dict(rotate_mb=rotate_mb, rotate_s=rotate_s, flush_s=flush_s, fsync=fsync,
                          compression=compression, level=level, view_hz=float(view_hz), max_total_mb=max_total_mb,
                          max_age_s=max_age_s, min_free_mb=float(min_free_mb), on_full=on_full,
                          resume=resume, state_rows=state_rows)
        self._min_free_mb = float(min_free_mb)
        self._dead: str | None = None
        self._slots, self._ev_slots = ring_slots, event_slots
        self._drop = drop_when_full
        self._namer = self._namer_for(os.fspath(path_or_dir), prefix)
        self._proc = None
        self._shm = None
        self._prod: ring.Producer | None = None
        self._files: list[str] | None = None
        self.committed = 0
        self._ev_lock = threading.Lock()   # events come from the loop's thread and the command port's

    @staticmethod
    def _namer_for(path: str, prefix: str) -> FileNamer:
        if path.endswith(".mcap"):
            directory = os.path.dirname(path) or "."
            stem = os.path.basename(path)[:-5]
            return FileNamer(directory, stem, path, prefix=stem)
        stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
        return FileNamer(path, f"{prefix}-{stamp}", prefix=prefix)

    # --- lifecycle (not real-time) -------------------------------------------------------------
    def start(self) -> CycleLogger:
        """Create the ring, spawn the writer, wait until the first file holds the config."""
        if self._proc is not None:
            return self
        d = self._namer.directory
        if not os.path.isdir(d):
            raise InputError(f"{d}: log directory does not exist")
        check_start(d, self._min_free_mb)
        rows = len(self.state_rows)
        self._shm = shared_memory.SharedMemory(create=True, size=ring.block_size(self._slots, self._ev_slots, rows))
        # every page written once now, header included: the loop's first pass over the ring then
        # takes no page faults, and its pages are present when the daemon locks the pages touched so far
        self._shm.buf[:] = bytes(len(self._shm.buf))
        self._prod = ring.Producer(self._shm.buf, self._slots, self._ev_slots, rows)
        origin = time.time_ns()
        msg = {"schema_version": SCHEMA_VERSION, "run_id": secrets.token_hex(8), "log_time_origin_ns": origin,
               "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"), "config": self._config}
        params = WriterParams(self._shm.name, self._slots, self._ev_slots, self._namer, msg, origin, **self._opts)
        self._params = params
        blob = pickle.dumps(params)
        # A new session: a Ctrl-C at the terminal reaches the daemon, which then closes the log in order.
        self._proc = subprocess.Popen([sys.executable, "-m", "stoftsmc_daemon.log.writer_main"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True)
        self._proc.stdin.write(struct.pack("<I", len(blob)) + blob)
        self._proc.stdin.flush()
        kind, value = self._answer(_START_TIMEOUT_S)
        if kind != "ready":
            self._abort()
            raise (InputError if kind == "error" else RuntimeFault)(value)
        return self

    def __enter__(self) -> CycleLogger:
        return self.start()

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.close()
        except RuntimeFault:
            if exc_type is None:
                raise

    @property
    def writer_pid(self) -> int | None:
        """PID of the writer process (None before start)."""
        return self._proc.pid if self._proc is not None else None

    def writer_alive(self) -> bool:
        """True while the writer process runs (not real-time: a system call). A dead writer means commits
        fill the ring and then drop; the supervisor should check this at its own rate."""
        return self._proc is not None and self._proc.poll() is None

    def health(self, now_ns: int) -> int:
        """[RT, two shared-memory loads; one waitpid only when the heartbeat is stale] The writer's state.

        Returns :data:`~.ring.STATUS_OK`, ``STATUS_FULL_STOP`` (the log folder reached ``min_free_mb`` and
        ``on_full=stop``: the caller should start its controlled stop), ``STATUS_FULL_DROP`` (``on_full=drop``:
        logging has stopped, control may go on) or ``STATUS_WRITER_DEAD`` (the writer process has exited:
        detected within DEAD_AFTER_NS plus one call; the caller should start its controlled stop; records
        committed from now on are kept in the ring and :meth:`close` writes them to a last file).
        ``now_ns``: CLOCK_MONOTONIC, e.g. ``time.monotonic_ns()``.
        """
        prod = self._prod
        if prod is None:
            return STATUS_OK
        if now_ns - prod.writer_beat_ns() > DEAD_AFTER_NS and self._dead is None and self._proc.poll() is not None:
            self._dead = f"log writer exited (exit code {self._proc.returncode})"
        return STATUS_WRITER_DEAD if self._dead is not None else prod.writer_status()

    def health_reason(self, status: int) -> str:
        """[non-RT] One line for a :meth:`health` result."""
        return {STATUS_OK: "log writer running",
                STATUS_FULL_STOP: f"log folder {self._namer.directory} reached log.min_free_mb "
                                  f"({self._min_free_mb:g} MB): controlled stop (log.on_full=stop)",
                STATUS_FULL_DROP: f"log folder {self._namer.directory} reached log.min_free_mb "
                                  f"({self._min_free_mb:g} MB): logging stopped, control goes on (log.on_full=drop)",
                STATUS_WRITER_DEAD: f"{self._dead}: controlled stop"}.get(status, f"log status {status}")

    @property
    def dropped(self) -> int:
        """Records dropped because the ring was full (each is in a ``log_gap`` event)."""
        return self._prod.dropped_total if self._prod is not None else 0

    # --- the tick's path -------------------------------------------------------------------------
    def commit(self) -> bool:
        """Hand ``record`` and ``ctrl_state`` to the writer (one copy of the ring row). Real-time: never
        blocks when dropping.

        Returns False if the ring was full and the record was dropped (``drop_when_full``).
        """
        prod = self._prod
        if prod is None:
            raise RuntimeFault("CycleLogger.commit() before start() or after close()")
        if not self._drop:
            while not prod.has_room():  # offline only: wait for the writer instead of dropping
                time.sleep(0.0005)
        ok = prod.put_cycle(self._rec_bytes, self._tick)
        self.committed += 1
        return ok

    def _tick(self) -> int:
        return int(self.record["tick"][0])

    # --- events and close (not real-time, but cheap: one JSON encode and a copy) -----------------
    def event(self, level: str, kind: str, reason: str, tick: int | None = None, *, t: float | None = None,
              data: dict | None = None) -> bool:
        """Log ``{tick, t, level, kind, reason[, data]}``. tick defaults to the record's current tick and
        t (s) to the record's t, advanced by (tick - record tick) * h with h = t / tick of the record. level: one of :data:`~.schema.EVENT_LEVELS`. False if the event ring was full.
        """
        if level not in EVENT_LEVELS:
            raise ValueError(f"event level {level!r}: expected one of {', '.join(EVENT_LEVELS)}")
        if self._prod is None:
            raise RuntimeFault("CycleLogger.event() before start() or after close()")
        rec_tick, rec_t = int(self.record["tick"][0]), float(self.record["t"][0])
        if tick is None:
            tick = rec_tick
        if t is None:
            t = rec_t if tick == rec_tick else rec_t + (tick - rec_tick) * self._h_estimate()
        ev = {"tick": int(tick), "t": float(t), "level": level, "kind": str(kind), "reason": str(reason)}
        if data:
            ev["data"] = data
        payload = codec.json_dumps(ev)
        with self._ev_lock:
            return self._prod.put_event(payload)

    def _h_estimate(self) -> float:
        """Tick period in s from the record (t = tick * h); NaN when tick is 0."""
        tick, t = int(self.record["tick"][0]), float(self.record["t"][0])
        return t / tick if tick else float("nan")

    def _answer(self, timeout: float) -> tuple[str, object]:
        """The writer's next JSON line, or ("dead", reason)."""
        if select.select([self._proc.stdout], [], [], timeout)[0]:
            line = self._proc.stdout.readline()
            if line:
                kind, value = json.loads(line)
                return kind, value
        self._proc.poll()
        return "dead", f"log writer exited (exit code {self._proc.returncode})"

    def close(self) -> list[str]:
        """Finish the file set (waits for the writer). Idempotent. Returns the files written, in order.

        Raises RuntimeFault if the writer died: its last file is then truncated (see ``stoftsmc log-recover``).
        """
        if self._files is not None:
            return self._files
        if self._proc is None:
            self._files = []
            return self._files
        self._prod.publish_pending_lost()
        try:
            self._proc.stdin.write(b"close\n")
            self._proc.stdin.close()
        except (BrokenPipeError, OSError):
            pass
        kind, value = self._answer(_CLOSE_TIMEOUT_S)
        try:
            self._proc.wait(_CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        files = value if kind == "done" else self._namer.existing()
        salvaged = None
        if kind != "done":
            salvaged = salvage(self._shm.buf, self._prod, self._params, files, value)
        self._release()
        self._files = list(files) + ([salvaged] if salvaged else [])
        if kind != "done":
            last = files[-1] if files else "the log"
            also = f"; {salvaged} holds the ticks still in the ring and the event" if salvaged else ""
            raise RuntimeFault(f"{value}; {last} is truncated: run `stoftsmc log-recover {last} OUT`{also}")
        return self._files

    def _abort(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        self._release()
        self._proc = None

    def _release(self) -> None:
        if self._prod is not None:
            self._prod.release()
            self._prod = None
        if self._proc is not None:
            for pipe in (self._proc.stdin, self._proc.stdout):
                try:
                    pipe.close()
                except OSError:
                    pass
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None
