"""The last seconds of a run's log, read through the files' chunk indexes.

The daemon's report at exit shows figures of the run's end. Read whole, a log costs its length: 60 s
of compact 1 kHz records (14 MB) took 0.21-0.49 s here with ``read_log``, so an hour takes 12-29 s and a
day of a service's logs (about 21 GB) far longer, while systemd gives the whole stop
``TimeoutStopSec=`` (10 s) from ``STOPPING=1``. Here only the chunks that hold the window are read and
decompressed (a 10 s window of that log: 0.02 s).
"""

from __future__ import annotations

import numpy as np
from mcap.reader import make_reader

from stoftsmc_base.errors import LogFormatError

from . import codec
from .block import decode_block
from .ros2 import decode_string_msg
from .schema import TOPIC_BLOCK, TOPIC_CONFIG, TOPIC_CYCLE


def read_tail(paths: list[str], seconds: float) -> tuple[np.ndarray, dict, bool]:
    """The records (``RECORD_DTYPE``; ``e1``, ``e2`` rebuilt in a compact log, as the reader does) of the
    last ``seconds`` of controller time in ``paths``, one run's complete files in order; the run's config;
    and whether they are every record of those files. A file without a summary (unfinished) raises
    LogFormatError."""
    parts: list[np.ndarray] = []
    config: dict = {}
    start: int | None = None
    whole = True
    for path in reversed(paths):
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise LogFormatError(f"{path}: no MCAP summary (an unfinished file: "
                                     "`stoftsmc log-recover` completes it)")
            if start is None:
                start = summary.statistics.message_end_time - int(seconds * 1e9)
            meta = next((codec.json_loads(decode_string_msg(m.data).encode())     # a just-written log: CDR
                         for _, _, m in reader.iter_messages(topics=[TOPIC_CONFIG])), None)
            if meta is None:
                raise LogFormatError(f"{path}: no {TOPIC_CONFIG} message (not a stoftsmc log?)")
            config = config or meta.get("config", {})
            version = meta.get("schema_version")
            compact = meta.get("level", "full") == "compact"
            topic = TOPIC_BLOCK if compact else TOPIC_CYCLE
            payloads = [m.data for _, _, m in reader.iter_messages(topics=[topic], starting_at=start)]
            in_file = sum(n for cid, n in summary.statistics.channel_message_counts.items()
                          if summary.channels[cid].topic == topic)
        if compact:
            rows = np.concatenate([decode_block(p, version) for p in payloads]) if payloads else None
            if rows is not None:
                rows["e1"] = rows["q_ref"] - rows["q"]
                rows["e2"] = rows["v_ref"] - rows["v"]
        else:
            rows = codec.decode_cycles(payloads, version) if payloads else None
        if rows is not None:
            parts.append(rows)
        if len(payloads) < in_file:          # this file began before the window: the files before it are older
            whole = False
            break
    if not parts:
        raise LogFormatError(f"{paths[-1]}: no {TOPIC_CYCLE} or {TOPIC_BLOCK} messages")
    return np.concatenate(parts[::-1]), config, whole
