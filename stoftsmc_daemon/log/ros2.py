"""ROS 2 side of the log: message definitions and CDR encoders for the standard topics, QoS metadata.

The file profile is ``ros2`` and every channel is CDR with a ``ros2msg`` schema, so
rosbag2 tools, ``rosbags`` and ``mcap-ros2-support`` decode every message:

- ``/stoftsmc/cycle`` ``stoftsmc_msgs/msg/Cycle`` and ``/stoftsmc/block``
  ``stoftsmc_msgs/msg/CycleBlock`` (see :mod:`.schema`, :mod:`.block`);
- ``/stoftsmc/config`` ``std_msgs/msg/String``: the run config as JSON text, once per file,
  offered ``transient_local`` (latched); the same JSON is the file's MCAP Metadata ``stoftsmc``;
- ``/stoftsmc/events`` ``std_msgs/msg/String``: each event as JSON text (the reader's source);
- ``/rosout`` ``rcl_interfaces/msg/Log``: the same events for ROS tools (name ``stoftsmc.<kind>``);
- ``/stoftsmc/commands`` ``std_msgs/msg/String``: the command port's requests (the events of kind
  ``command``, docs/command-port.md) as JSON text;
- ``/joint_states`` ``sensor_msgs/msg/JointState`` with the URDF's joint names (Foxglove's 3D panel),
  on the ticks written to ``/stoftsmc/cycle``.
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET

import numpy as np

from .schema import CDR_HEADER, N_JOINTS

STRING_MSG = "string data\n"
TIME_MSG = "int32 sec\nuint32 nanosec\n"
HEADER_MSG = "builtin_interfaces/Time stamp\nstring frame_id\n"
LOG_MSG = ("byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
           "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\nstring function\n"
           "uint32 line\n")
JOINT_STATE_MSG = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
_SEP = "=" * 80 + "\n"


def with_deps(main: str, *deps: tuple[str, str]) -> str:
    """A ``ros2msg`` schema text: the message, then each dependency after a ``MSG: name`` separator."""
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


SCHEMAS = {
    "std_msgs/msg/String": STRING_MSG,
    "rcl_interfaces/msg/Log": with_deps(LOG_MSG, ("builtin_interfaces/Time", TIME_MSG)),
    "sensor_msgs/msg/JointState": with_deps(JOINT_STATE_MSG, ("std_msgs/Header", HEADER_MSG),
                                            ("builtin_interfaces/Time", TIME_MSG)),
}

_QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: {durability}\n"
        "  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n"
        "  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n"
        "  avoid_ros_namespace_conventions: false\n")
#: ``offered_qos_profiles`` channel metadata (rosbag2's YAML): reliable; latched = transient_local
QOS_VOLATILE = _QOS.format(durability=2)
QOS_LATCHED = _QOS.format(durability=1)

LOG_LEVELS = {"debug": 10, "info": 20, "warning": 30, "error": 40, "fault": 50}


class _Cdr:
    """A little-endian CDR body under construction; alignment is relative to the body's start."""

    def __init__(self):
        self.b = bytearray()

    def align(self, n: int) -> None:
        self.b += bytes(-len(self.b) % n)

    def u32(self, x: int) -> None:
        self.align(4)
        self.b += struct.pack("<I", x)

    def i32(self, x: int) -> None:
        self.align(4)
        self.b += struct.pack("<i", x)

    def u8(self, x: int) -> None:
        self.b.append(x)

    def string(self, s: str) -> None:
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.b += data

    def f64s(self, xs) -> None:
        self.u32(len(xs))
        self.align(8)
        self.b += np.asarray(xs, dtype="<f8").tobytes()

    def bytes(self) -> bytes:
        return CDR_HEADER + bytes(self.b)


def string_msg(text: str) -> bytes:
    c = _Cdr()
    c.string(text)
    return c.bytes()


def decode_string_msg(payload: bytes) -> str:
    """The text of a CDR ``std_msgs/msg/String``; ValueError if it is not one."""
    if payload[:4] != CDR_HEADER or len(payload) < 8:
        raise ValueError("not a little-endian CDR std_msgs/msg/String")
    (n,) = struct.unpack_from("<I", payload, 4)
    if n < 1 or 8 + n > len(payload):
        raise ValueError("CDR string length out of range")
    return payload[8:8 + n - 1].decode()


def _stamp(c: _Cdr, ns: int) -> None:
    c.i32(ns // 1_000_000_000)
    c.u32(ns % 1_000_000_000)


def log_msg(event: dict, stamp_ns: int) -> bytes:
    """An event as ``rcl_interfaces/msg/Log``: level from the event's, name ``stoftsmc.<kind>``, msg the reason."""
    c = _Cdr()
    _stamp(c, stamp_ns)
    c.u8(LOG_LEVELS.get(event.get("level"), 20))
    c.string(f"stoftsmc.{event.get('kind', 'event')}")
    c.string(str(event.get("reason", "")))
    c.string("")
    c.string(f"tick {event.get('tick')}")
    c.u32(0)
    return c.bytes()


def joint_state_msg(names: list[str], stamp_ns: int, q, v, tau) -> bytes:
    c = _Cdr()
    _stamp(c, stamp_ns)
    c.string("")
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.f64s(q)
    c.f64s(v)
    c.f64s(tau)
    return c.bytes()


def urdf_joint_names(path: str | None, n: int = N_JOINTS) -> list[str]:
    """The first ``n`` movable joints of a URDF in document order (a serial arm's chain order, which is
    pinocchio's); ``joint_1``... if the file cannot be read."""
    try:
        root = ET.parse(path).getroot()
        names = [j.get("name") for j in root.iter("joint") if j.get("type") in ("revolute", "continuous", "prismatic")]
    except (OSError, ET.ParseError, TypeError):
        names = []
    if len(names) < n:
        return [f"joint_{i + 1}" for i in range(n)]
    return names[:n]
