"""Single-producer single-consumer rings in one shared-memory block (tick process -> writer process).

Layout (all little-endian, offsets in bytes)::

    0    u64 cycle write count   (producer)      |  each counter on its own 64-byte line
    64   u64 cycle read count    (consumer)      |  so the two processes do not share one
    128  u64 event write count   (producer)      |
    192  u64 event read count    (consumer)      |
    256  i64 lost, from_tick, to_tick: drops still pending at close (producer, written last)
    320  u64 writer status: 0 writing, 1 out of space with policy stop, 2 out of space, dropping (consumer)
    384  u64 writer heartbeat: CLOCK_MONOTONIC ns of the writer's last loop pass (consumer)
    512  cycle slots: slots x (i64 lost, i64 from_tick, i64 to_tick, ring row: schema.ring_dtype(state rows))
    ...  event slots: ev_slots x (u32 length, JSON bytes) of EVENT_SLOT bytes

A slot's lost/from/to say how many ticks the producer dropped (ring full) just
before this record. Counters only grow; slot = count % slots. The producer
publishes a slot by storing the write count after filling it; the consumer
frees slots by storing the read count after copying them out. This relies on
x86-64 store ordering (TSO) and aligned 8-byte stores being atomic, as CPython
gives no fences; see the package docstring's limitations.
"""

from __future__ import annotations

import struct

import numpy as np

from .schema import ring_dtype

HEADER_SIZE = 512
EVENT_SLOT = 1024
_CW, _CR, _EW, _ER, _PENDING, _STATUS, _BEAT = 0, 8, 16, 24, 32, 40, 48  # indices into the u64 view
STATUS_OK, STATUS_FULL_STOP, STATUS_FULL_DROP = 0, 1, 2
_META = struct.Struct("<qqq")
_ZERO_META = bytes(_META.size)


def slot_dtype(state_rows: int) -> np.dtype:
    """One cycle slot of a ring whose rows carry ``state_rows`` rows of caller state."""
    return np.dtype([("lost", "<i8"), ("from_tick", "<i8"), ("to_tick", "<i8"), ("rec", ring_dtype(state_rows))])


def block_size(slots: int, ev_slots: int, state_rows: int = 0) -> int:
    """Bytes of shared memory for a ring of ``slots`` cycle records and ``ev_slots`` events."""
    return HEADER_SIZE + slots * slot_dtype(state_rows).itemsize + ev_slots * EVENT_SLOT


class Producer:
    """The tick side. Real-time: :meth:`put_cycle` does one memcpy and one counter store, never blocks."""

    def __init__(self, buf: memoryview, slots: int, ev_slots: int, state_rows: int = 0):
        self._buf = buf
        self._hdr = buf[:HEADER_SIZE].cast("Q")
        self._slots, self._ev_slots = slots, ev_slots
        self._slot_size = slot_dtype(state_rows).itemsize
        self._ev_base = HEADER_SIZE + slots * self._slot_size
        self._w = 0
        self._r_seen = 0  # last read count seen; re-read from shared memory only when the ring looks full
        self._ew = 0
        self.lost = 0  # ticks dropped since the last published slot
        self.lost_from = self.lost_to = -1
        self.dropped_total = 0
        self.events_dropped = 0

    def put_cycle(self, rec: memoryview, tick_of) -> bool:
        """Copy ``rec`` (RECORD_DTYPE bytes) into the next slot; False (and counted) if the ring is full.

        ``tick_of`` is a callable returning the record's tick, called only when dropping.
        """
        w = self._w
        if w - self._r_seen >= self._slots:
            self._r_seen = self._hdr[_CR]
            if w - self._r_seen >= self._slots:
                tick = tick_of()
                if self.lost == 0:
                    self.lost_from = tick
                self.lost += 1
                self.lost_to = tick
                self.dropped_total += 1
                return False
        off = HEADER_SIZE + (w % self._slots) * self._slot_size
        self._buf[off + 24:off + self._slot_size] = rec
        if self.lost:
            _META.pack_into(self._buf, off, self.lost, self.lost_from, self.lost_to)
            self.lost = 0
        else:
            self._buf[off:off + 24] = _ZERO_META
        self._w = w + 1
        self._hdr[_CW] = w + 1  # publish: the consumer may now read the slot
        return True

    def release(self) -> None:
        """Drop the views into shared memory so the block can be closed."""
        self._hdr.release()

    def writer_status(self) -> int:
        """STATUS_OK, STATUS_FULL_STOP or STATUS_FULL_DROP, as the writer last set it (one load)."""
        return self._hdr[_STATUS]

    def writer_beat_ns(self) -> int:
        """CLOCK_MONOTONIC ns of the writer's last loop pass (0 before its first)."""
        return self._hdr[_BEAT]

    def has_room(self) -> bool:
        """True if a cycle slot is free now (reads the consumer's counter)."""
        self._r_seen = self._hdr[_CR]
        return self._w - self._r_seen < self._slots

    def put_event(self, payload: bytes) -> bool:
        """Copy one JSON event (truncated to the slot) into the event ring; False if full."""
        e = self._ew
        if e - self._hdr[_ER] >= self._ev_slots:
            self.events_dropped += 1
            return False
        payload = payload[:EVENT_SLOT - 4]
        off = self._ev_base + (e % self._ev_slots) * EVENT_SLOT
        struct.pack_into("<I", self._buf, off, len(payload))
        self._buf[off + 4:off + 4 + len(payload)] = payload
        self._ew = e + 1
        self._hdr[_EW] = e + 1
        return True

    def publish_pending_lost(self) -> None:
        """At close: hand the drops not yet attached to a slot to the consumer."""
        self._hdr[_PENDING], self._hdr[_PENDING + 1], self._hdr[_PENDING + 2] = (
            self.lost, self.lost_from & 0xFFFFFFFFFFFFFFFF, self.lost_to & 0xFFFFFFFFFFFFFFFF)


class Consumer:
    """The writer side: copies published slots out, then frees them."""

    def __init__(self, buf: memoryview, slots: int, ev_slots: int, state_rows: int = 0):
        self._buf = buf
        self._hdr = buf[:HEADER_SIZE].cast("Q")
        self._slots, self._ev_slots = slots, ev_slots
        slot = slot_dtype(state_rows)
        self._ring = np.ndarray((slots,), slot, buffer=buf, offset=HEADER_SIZE)
        self._ev_base = HEADER_SIZE + slots * slot.itemsize
        self._r = 0
        self._er = 0

    def take_cycles(self, limit: int | None = None) -> np.ndarray:
        """Copy of the published slots not yet taken (shape (n,), :func:`slot_dtype`), oldest first."""
        w = self._hdr[_CW]
        n = w - self._r
        if limit is not None:
            n = min(n, limit)
        if n <= 0:
            return self._ring[:0].copy()
        idx = np.arange(self._r, self._r + n) % self._slots
        out = self._ring[idx]  # fancy indexing copies, so the slots can be freed at once
        self._r += n
        self._hdr[_CR] = self._r
        return out

    def adopt(self) -> int:
        """Continue where a dead consumer stopped (its read counts); returns the cycle read count."""
        self._r, self._er = int(self._hdr[_CR]), int(self._hdr[_ER])
        return self._r

    def slot_row(self, count: int):
        """A copy of the row in slot ``count % slots`` (:func:`.schema.ring_dtype`)."""
        return self._ring[count % self._slots]["rec"].copy()

    def status(self) -> int:
        return self._hdr[_STATUS]

    def set_status(self, status: int) -> None:
        self._hdr[_STATUS] = status

    def beat(self, now_ns: int) -> None:
        self._hdr[_BEAT] = now_ns

    def take_events(self) -> list[bytes]:
        """The published event payloads not yet taken, oldest first."""
        e = self._hdr[_EW]
        out = []
        while self._er < e:
            off = self._ev_base + (self._er % self._ev_slots) * EVENT_SLOT
            (n,) = struct.unpack_from("<I", self._buf, off)
            out.append(bytes(self._buf[off + 4:off + 4 + n]))
            self._er += 1
        self._hdr[_ER] = self._er
        return out

    def release(self) -> None:
        """Drop the views into shared memory so the block can be closed."""
        self._hdr.release()
        self._ring = None

    def pending_lost(self) -> tuple[int, int, int]:
        """(lost, from_tick, to_tick) published by :meth:`Producer.publish_pending_lost`."""
        vals = [int(np.int64(np.uint64(self._hdr[_PENDING + i]))) for i in range(3)]
        return vals[0], vals[1], vals[2]
