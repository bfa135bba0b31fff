"""A tolerant, fast MCAP data-section reader: everything readable, in file order, and why it stopped.

The ``mcap`` package's readers either need the summary (absent in a file whose
writer was killed) or raise mid-stream; replay and log-recover instead want
every whole record before the damage and a plain statement of where it is.
Record layouts follow the MCAP spec (https://mcap.dev/spec): each record is
``opcode u8, length u64, body``; strings are ``u32 length + UTF-8``.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time; data is the rest
_CHUNK = struct.Struct("<QQQI")  # message_start_time, message_end_time, uncompressed_size, uncompressed_crc
_FOOTER_LEN = 1 + 8 + 20  # opcode, length, summary_start u64, summary_offset_start u64, summary_crc u32


class NotMcapError(ValueError):
    """The bytes do not start with the MCAP magic."""


@dataclass
class Scan:
    """What :func:`scan` could read.

    schemas: id -> (name, encoding, data); channels: id -> (topic, schema_id, message_encoding, metadata);
    messages: (channel_id, sequence, log_time ns, publish_time ns, data) in file order;
    complete: the data section ended and the footer and closing magic are present;
    stop: why reading stopped before the end of the data section (None if it did not).
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    complete: bool = False
    stop: str | None = None
    size: int = 0
    profile: str = ""
    channel_meta: dict = field(default_factory=dict)  # id -> {key: value}


def _str(buf, p: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, p)
    return bytes(buf[p + 4:p + 4 + n]).decode(), p + 4 + n


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _records(buf, pos: int, end: int, out: Scan, top: bool) -> int | None:
    """Parse records in buf[pos:end] into ``out``; returns the offset where it stopped, None at DataEnd/Footer."""
    msgs = out.messages
    unpack_rec, unpack_msg = _REC.unpack_from, _MSG.unpack_from
    while pos + 9 <= end:
        op, length = unpack_rec(buf, pos)
        body, nxt = pos + 9, pos + 9 + length
        if nxt > end:
            out.stop = f"record cut off at byte {pos}" if top else f"chunk record cut off at byte {pos}"
            return pos
        if op == OP_MESSAGE:
            ch, seq, lt, pt = unpack_msg(buf, body)
            msgs.append((ch, seq, lt, pt, bytes(buf[body + 22:nxt])))
        elif op == OP_CHUNK and top:
            try:
                _, _, usize, crc = _CHUNK.unpack_from(buf, body)
                comp, p = _str(buf, body + 28)
                (rlen,) = struct.unpack_from("<Q", buf, p)
                raw = _decompress(comp, buf[p + 8:p + 8 + rlen], usize)
                if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
                    raise ValueError("size or CRC mismatch")
            except Exception as exc:  # any damage inside one chunk ends the readable part of the file
                out.stop = f"unreadable chunk at byte {pos} ({exc})"
                return pos
            _records(memoryview(raw), 0, len(raw), out, False)
            if out.stop:
                return pos
        elif op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", buf, body)
            name, p = _str(buf, body + 2)
            enc, p = _str(buf, p)
            (n,) = struct.unpack_from("<I", buf, p)
            out.schemas[sid] = (name, enc, bytes(buf[p + 4:p + 4 + n]))
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, p = _str(buf, body + 4)
            enc, p = _str(buf, p)
            out.channels[cid] = (topic, sid, enc)
            (mlen,) = struct.unpack_from("<I", buf, p)
            p, mend, meta = p + 4, p + 4 + mlen, {}
            while p < mend:
                k, p = _str(buf, p)
                v, p = _str(buf, p)
                meta[k] = v
            out.channel_meta[cid] = meta
        elif op == OP_HEADER and top:
            out.profile, _ = _str(buf, body)
        elif op in (OP_DATA_END, OP_FOOTER) and top:
            return None
        pos = nxt
    if pos != end:
        out.stop = f"record cut off at byte {pos}"
    elif top:
        out.stop = f"file ends at byte {end} without a data-end record"
    return pos


def scan(data: bytes) -> Scan:
    """Read every whole record of an MCAP file's data section (bytes of the whole file)."""
    if data[:8] != MAGIC:
        raise NotMcapError("not an MCAP file")
    out = Scan(size=len(data))
    buf = memoryview(data)
    stopped = _records(buf, 8, len(data), out, True)
    n = len(data)
    out.complete = (stopped is None and n >= 8 + _FOOTER_LEN + 8 and data[-8:] == MAGIC
                    and data[n - 8 - _FOOTER_LEN] == OP_FOOTER)
    return out


def scan_file(path: str) -> Scan:
    """Read and scan one file; every failure is one :class:`LogFormatError` line naming it."""
    from stoftsmc_base.errors import LogFormatError

    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise LogFormatError(f"{path}: cannot read: {exc.strerror}") from exc
    if not data:
        raise LogFormatError(f"{path}: empty file (0 bytes)")
    try:
        return scan(data)
    except NotMcapError:
        raise LogFormatError(f"{path}: not an MCAP file") from None
