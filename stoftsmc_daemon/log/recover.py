"""Rewrite a damaged (e.g. writer killed) MCAP file as a complete, indexed one.

Works on any MCAP, not only stoftsmc logs: every whole record before the damage
is copied in order, with the original schemas, channels, times and sequence
numbers; the ``mcap`` writer then adds the summary and indexes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from mcap.writer import CompressionType, Writer

from stoftsmc_base.errors import LogFormatError

from .scan import scan_file


@dataclass
class RecoverReport:
    """messages: written to dst; per_topic: topic -> count; complete_input: src already had its footer;
    stop: where and why reading src stopped (None if it did not); lost_bytes: bytes of src after that point."""

    messages: int
    per_topic: dict
    complete_input: bool
    stop: str | None
    lost_bytes: int


def recover(src: str, dst: str, *, force: bool = False) -> RecoverReport:
    """Write ``dst`` from the readable part of ``src``. Raises LogFormatError for unusable input."""
    if not os.path.isfile(src):
        raise LogFormatError(f"{src}: no such file")
    if os.path.exists(dst) and not force:
        raise LogFormatError(f"{dst}: already exists (use --force to overwrite)")
    if os.path.exists(dst) and os.path.samefile(src, dst):
        raise LogFormatError(f"{dst}: is the input file; write the recovered log elsewhere")
    sc = scan_file(src)
    if not sc.messages:
        raise LogFormatError(f"{src}: no readable messages ({sc.stop or 'empty data section'})")
    tmp = dst + ".part"
    per_topic: dict[str, int] = {}
    with open(tmp, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile=sc.profile, library="stoftsmc log-recover")
        schema_ids = {sid: w.register_schema(name, enc, body) for sid, (name, enc, body) in sc.schemas.items()}
        chan_ids = {cid: w.register_channel(topic, enc, schema_ids.get(sid, 0), sc.channel_meta.get(cid, {}))
                    for cid, (topic, sid, enc) in sc.channels.items()}
        topic_of = {cid: ch[0] for cid, ch in sc.channels.items()}
        for ch, seq, log_time, pub_time, payload in sc.messages:
            if ch not in chan_ids:
                continue  # a message whose channel record was lost cannot be described; skip it
            w.add_message(chan_ids[ch], log_time=log_time, publish_time=pub_time, data=payload, sequence=seq)
            per_topic[topic_of[ch]] = per_topic.get(topic_of[ch], 0) + 1
        w.finish()
    os.replace(tmp, dst)  # dst appears only when complete
    stop_at = _stop_offset(sc.stop)
    return RecoverReport(sum(per_topic.values()), per_topic, sc.complete, None if sc.complete else sc.stop,
                         0 if sc.complete or stop_at is None else os.path.getsize(src) - stop_at)


def _stop_offset(stop: str | None) -> int | None:
    """The byte offset named in a scan stop reason ('... at byte N ...')."""
    if not stop or " byte " not in stop:
        return None
    return int(stop.split(" byte ", 1)[1].split()[0])
