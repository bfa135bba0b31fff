"""One MCAP log file: schemas and channels registered at open, config first, then cycles and events.

Not real-time: :class:`LogFile` runs in the writer process. ``flush()`` closes the
open chunk (compressing it) and hands the bytes to the OS, which is what bounds
the data a SIGKILL can lose.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.records import DataEnd, Footer, Message
from mcap.writer import CompressionType, Writer

from . import codec
from .block import encode_block
from .ros2 import QOS_LATCHED, QOS_VOLATILE, SCHEMAS, joint_state_msg, log_msg, string_msg, urdf_joint_names
from .scan import MAGIC
from .schema import (
    BLOCK_SCHEMA_NAME,
    CYCLE_SCHEMA_NAME,
    TOPIC_BLOCK,
    TOPIC_COMMANDS,
    TOPIC_CONFIG,
    TOPIC_CYCLE,
    TOPIC_EVENTS,
    TOPIC_JOINTS,
    TOPIC_ROSOUT,
    block_ros2msg_definition,
    ros2msg_definition,
)

# Chunks are closed by time (flush), not size; the size bound only caps memory if flushes stall.
_CHUNK_BYTES = 8 * 1024 * 1024


class LogFile:
    """An open log file. ``config_msg``: the complete ``/stoftsmc/config`` message (a dict)."""

    def __init__(self, path: str, config_msg: dict, *, log_time_origin_ns: int, compression: str = "zstd",
                 compact: bool = False):
        self.path = path
        self._stream = open(path, "wb")
        self._origin = log_time_origin_ns
        self._w = Writer(self._stream, chunk_size=_CHUNK_BYTES,
                         compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                                      "none": CompressionType.NONE}[compression])
        self._w.start(profile="ros2", library="stoftsmc")
        vol, latched = {"offered_qos_profiles": QOS_VOLATILE}, {"offered_qos_profiles": QOS_LATCHED}
        cyc = self._w.register_schema(CYCLE_SCHEMA_NAME, "ros2msg", ros2msg_definition().encode())
        sid = {name: self._w.register_schema(name, "ros2msg", text.encode()) for name, text in SCHEMAS.items()}
        self._cycle = self._w.register_channel(TOPIC_CYCLE, "cdr", cyc, vol)
        self._config = self._w.register_channel(TOPIC_CONFIG, "cdr", sid["std_msgs/msg/String"], latched)
        self._events = self._w.register_channel(TOPIC_EVENTS, "cdr", sid["std_msgs/msg/String"], vol)
        self._rosout = self._w.register_channel(TOPIC_ROSOUT, "cdr", sid["rcl_interfaces/msg/Log"], vol)
        self._joints = self._w.register_channel(TOPIC_JOINTS, "cdr", sid["sensor_msgs/msg/JointState"], vol)
        self._commands = self._w.register_channel(TOPIC_COMMANDS, "cdr", sid["std_msgs/msg/String"], vol)
        self._cmd_seq = 0
        self._joint_names = urdf_joint_names((config_msg.get("config") or {}).get("urdf_path"))
        self._block = None
        if compact:
            blk = self._w.register_schema(BLOCK_SCHEMA_NAME, "ros2msg", block_ros2msg_definition().encode())
            self._block = self._w.register_channel(TOPIC_BLOCK, "cdr", blk, vol)
        self._block_seq = 0
        self._last_log_time = log_time_origin_ns
        self._ev_seq = 0
        self.cycles = 0
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.first_t: float | None = None
        text = codec.json_dumps(config_msg).decode()
        self._w.add_metadata("stoftsmc", {"run_config": text})
        self._w.add_message(self._config, log_time=self._origin, publish_time=self._origin, data=string_msg(text))
        self._w.flush()  # the config is on disk before the first tick
        self.good_size = self._stream.tell()     # bytes up to the end of the last whole chunk written

    def _log_time(self, t: float) -> int:
        """MCAP log_time in ns for controller time ``t`` s; non-finite t keeps the previous time."""
        if t == t and abs(t) < 1e9:
            self._last_log_time = self._origin + int(round(t * 1e9))
        return self._last_log_time

    def add_block(self, rows: np.ndarray, publish_ns: int) -> None:
        """Append ``rows`` (compact level) as one ``/stoftsmc/block`` message stamped with its first tick's time."""
        if not len(rows):
            return
        self._block_seq += 1
        self._w.add_message(self._block, log_time=self._log_time(float(rows["t"][0])), publish_time=publish_ns,
                            data=encode_block(rows), sequence=self._block_seq)
        self._count(rows)

    def _count(self, rows) -> None:
        if self.first_tick is None:
            self.first_tick, self.first_t = int(rows["tick"][0]), float(rows["t"][0])
        self.last_tick = int(rows["tick"][-1])
        self.cycles += len(rows)

    def add_views(self, rows: np.ndarray, publish_ns: int) -> None:
        """Full records of some ticks on ``/stoftsmc/cycle`` beside the blocks (compact level, for viewers)."""
        add = self._w.add_message
        for payload, tick, t in zip(codec.encode_cycles(rows), rows["tick"].tolist(), rows["t"].tolist()):
            add(self._cycle, log_time=self._log_time(t), publish_time=publish_ns, data=payload,
                sequence=tick & 0xFFFFFFFF)

    def add_joint_states(self, rows: np.ndarray, publish_ns: int) -> None:
        """``/joint_states`` (q, v, tau) for ``rows``, stamped with their log time."""
        names = self._joint_names
        for r in rows:
            lt = self._log_time(float(r["t"]))
            self._w.add_message(self._joints, log_time=lt, publish_time=publish_ns,
                                data=joint_state_msg(names, lt, r["q"], r["v"], r["tau"]), sequence=int(r["tick"]) & 0xFFFFFFFF)

    def add_cycles(self, rows: np.ndarray, publish_ns: int) -> None:
        """Append records ``rows`` (shape (n,), RECORD_DTYPE or schema.ring_dtype) in order (full level)."""
        if not len(rows):
            return
        ticks = rows["tick"].tolist()
        ts = rows["t"].tolist()
        add = self._w.add_message
        for payload, tick, t in zip(codec.encode_cycles(rows), ticks, ts):
            add(self._cycle, log_time=self._log_time(t), publish_time=publish_ns, data=payload,
                sequence=tick & 0xFFFFFFFF)
        self._count(rows)

    def add_event(self, event: dict, publish_ns: int) -> None:
        """Append one ``/stoftsmc/events`` message (dict with tick, t, level, kind, reason[, data])."""
        self._ev_seq += 1
        lt = self._log_time(float(event["t"]))
        self._w.add_message(self._events, log_time=lt, publish_time=publish_ns,
                            data=string_msg(codec.json_dumps(event).decode()), sequence=self._ev_seq)
        self._w.add_message(self._rosout, log_time=lt, publish_time=publish_ns, data=log_msg(event, lt),
                            sequence=self._ev_seq)
        if event.get("kind") == "command":   # the command port's requests, also on their own topic
            self._cmd_seq += 1
            self._w.add_message(self._commands, log_time=lt, publish_time=publish_ns,
                                data=string_msg(codec.json_dumps(event).decode()), sequence=self._cmd_seq)

    def flush(self, fsync: bool = False) -> None:
        """Close the open chunk and write it out (to the OS; to the disk too if ``fsync``)."""
        self._w.flush()
        if fsync:
            os.fsync(self._stream.fileno())
        self.good_size = self._stream.tell()

    def end_after_write_error(self, event: dict, publish_ns: int) -> bool:
        """[after a failed write, e.g. ENOSPC mid-chunk] Cut the file back to its last whole chunk, then
        append ``event`` and the footer: a complete file again (no summary: readers scan it).

        Cutting frees the unfinished chunk's bytes, so the few hundred bytes of the tail usually fit;
        False if even they do not (the file then ends at its last whole chunk: log-recover completes it).
        """
        with contextlib.suppress(OSError):
            self._stream.close()      # its buffer cannot be written; the descriptor is closed all the same
        b = RecordBuilder()
        self._ev_seq += 1
        lt = self._log_time(float(event["t"]))
        Message(channel_id=self._events, sequence=self._ev_seq, log_time=lt, publish_time=publish_ns,
                data=string_msg(codec.json_dumps(event).decode())).write(b)
        DataEnd(data_section_crc=0).write(b)
        Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
        tail = b.end() + MAGIC
        with open(self.path, "r+b") as f:
            f.truncate(self.good_size)
            try:
                f.seek(self.good_size)
                f.write(tail)
                f.flush()
                return True
            except OSError:
                f.truncate(self.good_size)
                return False

    @property
    def size(self) -> int:
        """Bytes written to the file so far (the open chunk not included)."""
        return self._stream.tell()

    def close(self) -> None:
        """Write the summary and footer: the file is complete and indexed."""
        self._w.finish()
        self._stream.close()
