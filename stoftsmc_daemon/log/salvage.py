"""After the writer process died: the tick process writes what is left in the ring to a last, complete file."""

from __future__ import annotations

import time
from dataclasses import replace

from .files import FileSet, WriterParams, resume_of
from .ring import Consumer, Producer
from .writer_proc import _drain, _gap_event


def salvage(buf, prod: Producer, params: WriterParams, files: list[str], reason: str) -> str | None:
    """[non-RT] Write the records and events the dead writer had not taken from the ring, then a
    ``log_writer_dead`` event, to one more file of the series (``file_index`` after ``files``), complete.

    Lost: what the writer had taken but not flushed (about ``flush_s`` of ticks). The file's ``resume``
    is the state after the last row the writer took (still in its slot unless the ring wrapped), so
    replay restarts there. Returns the file written, or None if it could not be written.
    """
    cons = Consumer(buf, params.slots, params.ev_slots, len(params.state_rows))
    try:
        taken = cons.adopt()  # the dead writer's read count: slot taken - 1 still holds its last row
        prev = cons.slot_row(taken - 1) if taken and prod._w - taken < params.slots else None
        p = replace(params, first_index=len(files) + 1, max_total_mb=None, max_age_s=None,
                    resume=resume_of(prev, params.state_rows) if prev is not None else None)
        out = FileSet(p)
        last_t = [float("nan"), -1]
        _drain(cons, out, last_t)
        if prod.lost:
            out.cur.add_event(_gap_event(prod.lost, prod.lost_from, prod.lost_to, last_t[0]), time.time_ns())
        out.cur.add_event({"tick": last_t[1], "t": last_t[0], "level": "fault", "kind": "log_writer_dead",
                           "reason": f"{reason}; this file holds the ticks it had not taken from the ring",
                           "data": {"first_tick": out.cur.first_tick}}, time.time_ns())
        return out.close()[-1]
    except OSError:
        return None
    finally:
        cons.release()
