"""The log's content, declared once: topics, the cycle field table, flag bits, schema texts.

Everything else derives from :data:`CYCLE_FIELDS`: the numpy record dtype the
1 kHz loop fills (:data:`RECORD_DTYPE`), the ``ros2msg`` definition embedded in
every file (:func:`ros2msg_definition`), the JSON schema describing a decoded
cycle (:func:`cycle_json_schema`) and the docs field table (:func:`markdown_table`, written by :mod:`.schema_files`).

Encoding (measured with ``bench/log_bench.py``, 2-core shared machine, medians):
CDR 724 B/tick raw (schema 1; 816 B since q_true and q_motor), ~667 B/tick after zstd, encode ~1-2 us/tick, decode ~1-3 us/tick;
the JSON alternative 1805 B/tick raw, ~802 B/tick zstd, encode ~80 us/tick, decode ~45 us/tick
(a 60 s log would take ~2.7 s to read, against a target well under 1 s), and it needs a
NaN convention. So ``/stoftsmc/cycle`` is ROS 2 CDR (little endian) with a ``ros2msg`` schema, so
Foxglove and any MCAP+ROS 2 reader decode it without project code; every field
is 8 bytes wide, so the CDR body is byte-for-byte the packed numpy record:
float64 round-trips bitwise, NaN payloads, -0.0 and subnormals included.
``/stoftsmc/config`` and ``/stoftsmc/events`` carry JSON text in a CDR ``std_msgs/msg/String``
(:mod:`.ros2`; the JSON's shape is :data:`CONFIG_JSON_SCHEMA` / :data:`EVENT_JSON_SCHEMA`, which
logs before the ros2 profile embedded as jsonschema channels); JSON has no NaN/inf, so non-finite
floats there are written as the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (see :mod:`.codec`).
The compact level's ``/stoftsmc/block`` is described in :mod:`.block`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: Bump when a field is added, removed, renamed or changes meaning; the reader refuses versions it
#: does not know (:data:`READABLE_VERSIONS`).
SCHEMA_VERSION = 3
N_JOINTS = 6

TOPIC_CYCLE = "/stoftsmc/cycle"
TOPIC_CONFIG = "/stoftsmc/config"
TOPIC_EVENTS = "/stoftsmc/events"
TOPIC_BLOCK = "/stoftsmc/block"
TOPIC_ROSOUT = "/rosout"
TOPIC_COMMANDS = "/stoftsmc/commands"   # command-port requests (events of kind "command"), JSON text
TOPIC_JOINTS = "/joint_states"
BLOCK_SCHEMA_NAME = "stoftsmc_msgs/msg/CycleBlock"
CYCLE_SCHEMA_NAME = "stoftsmc_msgs/msg/Cycle"
CONFIG_SCHEMA_NAME = "stoftsmc.Config"
EVENT_SCHEMA_NAME = "stoftsmc.Event"

# flags bitfield: bit i (i < 6) = joint i's command was saturated; faults above bit 8.
FLAG_SATURATED_SHIFT = 0
SATURATION_MASK = ((1 << N_JOINTS) - 1) << FLAG_SATURATED_SHIFT   # bits 0-5: the six joints' saturation
FLAG_FAULT = 1 << 8
FLAG_STALE_FEEDBACK = 1 << 9
FLAG_OVERRUN = 1 << 10          # first record after an overrun, i.e. right after the skipped ticks
FLAG_STOP_RAMP = 1 << 11        # controlled-stop ramp tick: tau is the law's torque scaled down
# bits 16-21: joint i's feedback was stale this tick (the law ran on its dead-reckoned q; replay
# re-runs the law with the same mask); bits 24-29: joint i's torque change was cut to its rate limit
FLAG_STALE_JOINT_SHIFT = 16
STALE_JOINT_MASK = ((1 << N_JOINTS) - 1) << FLAG_STALE_JOINT_SHIFT
FLAG_RATE_LIMITED_SHIFT = 24
RATE_LIMITED_MASK = ((1 << N_JOINTS) - 1) << FLAG_RATE_LIMITED_SHIFT

EVENT_LEVELS = ("debug", "info", "warning", "error", "fault")


class Field(NamedTuple):
    """One column of ``/stoftsmc/cycle``. kind: ``int`` (int64), ``float`` (float64) or ``joint`` (6 float64)."""

    name: str
    kind: str
    unit: str
    description: str


CYCLE_FIELDS: tuple[Field, ...] = (
    Field("tick", "int", "1", "tick index k since start (t = k*h); may jump when the loop skips overrun ticks"),
    Field("t", "float", "s", "controller time k*h"),
    Field("q", "joint", "rad", "measured joint position (stale joint: what the law ran on, dead-reckoned or the STO's prediction)"),
    Field("v", "joint", "rad/s", "joint velocity the law used"),
    Field("q_ref", "joint", "rad", "reference position"),
    Field("v_ref", "joint", "rad/s", "reference velocity"),
    Field("a_ref", "joint", "rad/s^2", "reference acceleration"),
    Field("e1", "joint", "rad", "position error"),
    Field("e2", "joint", "rad/s", "velocity error"),
    Field("s", "joint", "rad/s", "sliding variable"),
    Field("z2", "joint", "rad/s", "observer velocity state at the start of the tick"),
    Field("z3", "joint", "rad/s^2", "observer disturbance state at the start of the tick"),
    Field("tau_cmd", "joint", "N*m", "law output before saturation"),
    Field("tau", "joint", "N*m", "torque applied after saturation"),
    Field("current", "joint", "A", "motor current command or measurement"),
    Field("flags", "int", "bits", "bit i<6: joint i saturated; FLAG_FAULT=1<<8, FLAG_STALE_FEEDBACK=1<<9, FLAG_OVERRUN=1<<10, FLAG_STOP_RAMP=1<<11; bit 16+i: joint i stale; bit 24+i: joint i rate limited"),
    Field("d_true", "joint", "rad/s^2", "simulator's true lumped disturbance; NaN on a real arm"),
    Field("q_true", "joint", "rad", "simulator's true link position (what e1 metrics measure); NaN on a real arm"),
    Field("q_motor", "joint", "rad", "motor-side encoder position, joint side (a dual-encoder drive's 0x60E4:01); NaN where the drive reports none"),
    Field("wake_late_ns", "int", "ns", "how late the loop woke after its absolute deadline"),
    Field("compute_ns", "int", "ns", "time from wake to command sent"),
    Field("latency_ns", "int", "ns", "feedback age at use (0 in simulation)"),
)

FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in CYCLE_FIELDS)
#: Fields each older schema version lacks (the reader fills them with NaN): version 1 had no q_true,
#: versions 1 and 2 no q_motor.
ADDED_SINCE: dict[int, tuple[str, ...]] = {1: ("q_true", "q_motor"), 2: ("q_motor",)}
READABLE_VERSIONS = (1, 2, SCHEMA_VERSION)
_NUMPY = {"int": ("<i8", ()), "float": ("<f8", ()), "joint": ("<f8", (N_JOINTS,))}
_ROS = {"int": "int64", "float": "float64", "joint": f"float64[{N_JOINTS}]"}
_JSON = {"int": {"type": "integer"}, "float": {"type": "number"},
         "joint": {"type": "array", "items": {"type": "number"}, "minItems": N_JOINTS, "maxItems": N_JOINTS}}

#: Packed little-endian record, one row per tick; every field is 8-byte aligned so it is also the CDR body.
RECORD_DTYPE = np.dtype([(f.name, *_NUMPY[f.kind]) for f in CYCLE_FIELDS])


def record_dtype(version: int = SCHEMA_VERSION) -> np.dtype:
    """The packed record of schema ``version`` (an older one lacks the fields of :data:`ADDED_SINCE`)."""
    missing = ADDED_SINCE.get(version, ())
    return np.dtype([(f.name, *_NUMPY[f.kind]) for f in CYCLE_FIELDS if f.name not in missing])


def compact_fields(version: int = SCHEMA_VERSION) -> tuple[str, ...]:
    """The fields a compact block of schema ``version`` stores, in order."""
    missing = ADDED_SINCE.get(version, ())
    return tuple(n for n in FIELD_NAMES if n not in DERIVED_FIELDS and n not in missing)


#: Fields the ``compact`` level does not store. The reader rebuilds :data:`DIFFERENCE_FIELDS` from
#: stored fields (eq. 6: ``q_ref − q``, ``v_ref − v``); a re-run of the law rebuilds
#: :data:`LAW_FIELDS` (:func:`stoftsmc_daemon.log_rerun.complete`).
DIFFERENCE_FIELDS = ("e1", "e2")
LAW_FIELDS = ("s", "z2", "z3", "tau_cmd")
DERIVED_FIELDS = DIFFERENCE_FIELDS + LAW_FIELDS
COMPACT_FIELDS = tuple(n for n in FIELD_NAMES if n not in DERIVED_FIELDS)



def ring_dtype(state_rows: int) -> np.dtype:
    """A ring row: the record, then the caller's state block after the tick (``state_rows`` per-joint
    rows, named by the caller: :class:`.logger.CycleLogger`'s ``state_rows``) and its step count:
    what a replay needs to start at the next tick. The log does not interpret the block."""
    return np.dtype(RECORD_DTYPE.descr + [("ctrl_state", "<f8", (state_rows, N_JOINTS)), ("ctrl_steps", "<i8")])


def record_view_dtype(ring: np.dtype) -> np.dtype:
    """The record as the tick sees it: the cycle fields at their offsets inside a ``ring`` row."""
    return np.dtype({"names": list(RECORD_DTYPE.names),
                     "formats": [RECORD_DTYPE.fields[n][0] for n in RECORD_DTYPE.names],
                     "offsets": [RECORD_DTYPE.fields[n][1] for n in RECORD_DTYPE.names],
                     "itemsize": ring.itemsize})


#: CDR encapsulation header: representation CDR_LE (0x0001), options 0.
CDR_HEADER = b"\x00\x01\x00\x00"


def ros2msg_definition() -> str:
    """The ``ros2msg`` text embedded as the cycle schema (units as trailing comments)."""
    lines = [f"# stoftsmc cycle record, schema_version {SCHEMA_VERSION}; SI units"]
    lines += [f"{_ROS[f.kind]} {f.name}  # [{f.unit}] {f.description}" for f in CYCLE_FIELDS]
    return "\n".join(lines) + "\n"


def cycle_json_schema() -> dict:
    """JSON schema of one decoded cycle (as a dict of lists); documentation and export use."""
    return {
        "title": CYCLE_SCHEMA_NAME,
        "type": "object",
        "properties": {f.name: dict(_JSON[f.kind], description=f"[{f.unit}] {f.description}") for f in CYCLE_FIELDS},
        "required": list(FIELD_NAMES),
    }


_NONFINITE = {"oneOf": [{"type": "number"}, {"enum": ["NaN", "Infinity", "-Infinity"]}]}

CONFIG_JSON_SCHEMA = {
    "title": CONFIG_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "schema_version": {"type": "integer"},
        "run_id": {"type": "string", "description": "random id shared by all files of one run"},
        "file_index": {"type": "integer", "description": "1-based position in a rotated series"},
        "prev_last_tick": {"type": ["integer", "null"], "description": "last tick of the previous file, null in the first"},
        "level": {"enum": ["full", "compact"], "description": "what /stoftsmc/cycle and /stoftsmc/block hold"},
        "resume": {"type": ["object", "null"], "description": "the caller's state block after prev_last_tick "
                   "(after_tick, steps, state: {row name: one value per joint}), so replay can start at this "
                   "file; null in the first"},
        "log_time_origin_ns": {"type": "integer", "description": "MCAP log_time = origin + round(t*1e9)"},
        "created_utc": {"type": "string"},
        "config": {"type": "object", "description": "the caller's resolved config; non-finite floats as strings"},
    },
    "required": ["schema_version", "run_id", "file_index", "config"],
}

EVENT_JSON_SCHEMA = {
    "title": EVENT_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "tick": {"type": "integer"},
        "t": dict(_NONFINITE, description="[s] controller time"),
        "level": {"enum": list(EVENT_LEVELS)},
        "kind": {"type": "string", "description": "machine-readable kind, e.g. state, fault, log_gap"},
        "reason": {"type": "string", "description": "one human-readable line"},
        "data": {"type": "object", "description": "optional details, e.g. log_gap: lost, from_tick, to_tick"},
    },
    "required": ["tick", "t", "level", "kind", "reason"],
}


def block_ros2msg_definition() -> str:
    """The ``ros2msg`` text of ``/stoftsmc/block`` (compact level: many ticks per message)."""
    return ("# stoftsmc compact block, schema_version %d: the fields %s of count ticks,\n"
            "# per column bit-pattern differences of order 0-2, zigzag, byte-shuffled (see stoftsmc log/block.py)\n"
            "int64 first_tick\nuint32 count\nuint8[] data\n" % (SCHEMA_VERSION, ", ".join(COMPACT_FIELDS)))


def markdown_table() -> str:
    """The docs table of ``/stoftsmc/cycle`` fields (docs/log-format.md)."""
    rows = ["| field | type | unit | description |", "| --- | --- | --- | --- |"]
    rows += [f"| `{f.name}` | {_ROS[f.kind]} | {f.unit} | {f.description} |" for f in CYCLE_FIELDS]
    return "\n".join(rows) + "\n"
