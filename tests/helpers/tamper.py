"""Copy an MCAP log message by message, changing one, to try ``replay --check`` on a log it did not write.

``tamper(src, dst, edit)``: every schema, channel, message and metadata record copied in
order; ``edit(topic, data) -> data`` sees each message's payload (CDR bytes) and the metadata
dict under ``topic = "metadata:<name>"``. Helpers below change one value of a compact
``/stoftsmc/block`` or one gain of the run description. Not a test module.
"""

from __future__ import annotations

import json

from mcap.reader import make_reader
from mcap.writer import Writer

from stoftsmc_daemon.log.block import decode_block, encode_block
from stoftsmc_daemon.log.ros2 import decode_string_msg, string_msg
from stoftsmc_daemon.log.schema import TOPIC_BLOCK, TOPIC_CONFIG


def tamper(src, dst, edit) -> None:
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        w = Writer(f_out)
        w.start(profile="ros2", library="stoftsmc")
        schemas, channels = {}, {}
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, edit(f"metadata:{meta.name}", dict(meta.metadata)))
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas.get(channel.schema_id, 0), channel.metadata)
            w.add_message(channels[channel.id], log_time=msg.log_time, publish_time=msg.publish_time,
                          data=edit(channel.topic, msg.data), sequence=msg.sequence)
        w.finish()


def block_value(tick: int, field: str, joint: int, change):
    """An edit: ``change(value) -> value`` for ``field[joint]`` at ``tick`` inside whichever block holds it."""
    done = []

    def edit(topic, data):
        if topic != TOPIC_BLOCK:
            return data
        rows = decode_block(bytes(data))
        at = [i for i, k in enumerate(rows["tick"]) if k == tick]
        if not at:
            return data
        rows[field][at[0], joint] = change(rows[field][at[0], joint])
        done.append(tick)
        return encode_block(rows)

    edit.done = done
    return edit


def gain(path: tuple, change):
    """An edit of the run description (``/stoftsmc/config`` and the file's metadata): ``path`` into its dict."""
    def apply(d: dict) -> dict:
        node = d
        for p in path[:-1]:
            node = node[p]
        node[path[-1]] = change(node[path[-1]])
        return d

    def edit(topic, data):
        if topic == TOPIC_CONFIG:
            return string_msg(json.dumps(apply(json.loads(decode_string_msg(bytes(data))))))
        if topic == "metadata:stoftsmc":
            return {**data, "run_config": json.dumps(apply(json.loads(data["run_config"])))}
        return data

    return edit


def cycle_value(tick: int, field: str, index: int | None, change):
    """An edit of a full log's ``/stoftsmc/cycle`` record of ``tick``: ``field[index]`` (or a scalar field)."""
    from stoftsmc_daemon.log.codec import decode_cycles, encode_cycles
    from stoftsmc_daemon.log.schema import TOPIC_CYCLE

    done = []

    def edit(topic, data):
        if topic != TOPIC_CYCLE:
            return data
        rows = decode_cycles([bytes(data)])
        if int(rows["tick"][0]) != tick:
            return data
        if index is None:
            rows[field][0] = change(rows[field][0])
        else:
            rows[field][0, index] = change(rows[field][0, index])
        done.append(tick)
        return encode_cycles(rows)[0]

    edit.done = done
    return edit


def event(kind: str, change):
    """An edit of ``/stoftsmc/events`` (the reader's source of events): ``change(event) -> event`` for the
    first event of ``kind``; ``edit.done`` lists the events changed."""
    from stoftsmc_daemon.log.schema import TOPIC_EVENTS

    done: list[dict] = []

    def edit(topic, data):
        if topic != TOPIC_EVENTS or done:
            return data
        ev = json.loads(decode_string_msg(bytes(data)))
        if ev.get("kind") != kind:
            return data
        done.append(ev)
        return string_msg(json.dumps(change(ev)))

    edit.done = done
    return edit
