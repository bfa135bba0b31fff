"""What a drive master reports every tick, whatever the protocol: the :class:`Feedback` of the contract.

Position and velocity, per joint ``missing``/``enabled``/``fault`` flags, and drive
events (:class:`DriveEvent`: kind, the protocol's own code inside, text built only
when asked) in preallocated slots. A protocol module (e.g. ``cia402/drive_master.py``)
maps its own state reports and messages into these; the daemon's safety checks read
nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


@dataclass
class Counters:
    """Frames that were received but not used, cumulative since open(). Never raises, only counts."""

    bad_dlc: int = 0          # known identifier, wrong payload length
    unknown_id: int = 0       # identifier nobody configured (or extended/remote/error frame)
    late: int = 0             # feedback that arrived after its tick's collect() had ended (CiA 402: also
                              # a missed SYNC's answer that came in a later tick, before that tick's own)
    duplicate: int = 0        # a second copy of a drive's feedback frame within one tick
    error_frames: int = 0     # CAN error frames reported by the interface
    events: int = 0           # drive events received (CiA 402: EMCYs, heartbeat state changes)
    events_lost: int = 0      # events beyond a tick's event capacity (the per-joint flags still show them)

    def total_bad(self) -> int:
        return self.bad_dlc + self.unknown_id + self.late + self.duplicate + self.error_frames


class EventKind(IntEnum):
    """What a drive event means, whatever the protocol calls it."""

    FAULT = 1        # the drive reports an error (CiA 402: an EMCY with a code other than 0x0000)
    WARNING = 2      # the drive reports a condition that is not (yet) an error
    RESET = 3        # the drive reports its errors cleared (CiA 402: EMCY 0x0000)
    HEARTBEAT = 4    # the drive's heartbeat reports a new communication state (code: the protocol's state)


class DriveEvent:
    """One drive event: joint index (0-based), kind, and the protocol's own ``code`` and ``info``.

    Preallocated and overwritten in place (see :class:`DriveEvents`): copy the fields
    to keep one past its tick. ``str()`` builds the text (protocol wording) only when asked.
    """

    __slots__ = ("_describe", "code", "info", "joint", "kind")

    def __init__(self, describe: Callable[[DriveEvent], str]):
        self.joint = -1
        self.kind = EventKind.FAULT
        self.code = 0             # protocol's code (CiA 402: EMCY error code, or the NMT state of a heartbeat)
        self.info = 0             # protocol's detail (CiA 402: EMCY error register)
        self._describe = describe

    @property
    def is_fault(self) -> bool:
        return self.kind == EventKind.FAULT

    def __str__(self) -> str:
        return self._describe(self)

    def __repr__(self) -> str:
        return f"DriveEvent(joint={self.joint}, kind={self.kind.name}, code=0x{self.code:04X}, info=0x{self.info:X})"


class DriveEvents:
    """The events of one tick: a fixed number of preallocated :class:`DriveEvent` slots.

    ``add()`` fills the next slot in place (no allocation); past ``capacity`` it only
    counts in ``Counters.events_lost``. Index with ``events[i]`` for ``i < len(events)``.
    """

    def __init__(self, capacity: int, describe: Callable[[DriveEvent], str], counters: Counters):
        self.slots = [DriveEvent(describe) for _ in range(capacity)]
        self.count = 0
        self._counters = counters

    def clear(self) -> None:
        self.count = 0

    def add(self, joint: int, kind: EventKind, code: int, info: int = 0) -> None:
        self._counters.events += 1
        if self.count >= len(self.slots):
            self._counters.events_lost += 1
            return
        e = self.slots[self.count]
        e.joint, e.kind, e.code, e.info = joint, kind, code, info
        self.count += 1

    def __len__(self) -> int:
        return self.count

    def __getitem__(self, i: int) -> DriveEvent:
        if not 0 <= i < self.count:
            raise IndexError(i)
        return self.slots[i]


def _no_text(e: DriveEvent) -> str:
    return repr(e)


def _no_state(j: int) -> str:
    return "state unknown"


@dataclass
class Feedback:
    """One tick of protocol-neutral feedback; allocated once, overwritten in place every tick.

    Shapes are (n,) with n = number of joints (6). Values of a drive listed in
    ``missing`` are the last it sent (an answer after its tick's deadline included, see
    ``late``). ``enabled`` and ``fault``
    follow the drive's own state report, which a protocol may send only when it
    changes (CiA 402 statusword ``on_change``): up to a tick behind a state change;
    events arrive in the tick they are sent. ``describe_state(j)`` is the protocol's
    words for drive j's state (non-RT: for a fault reason).
    """

    q: np.ndarray             # rad, joint position
    v: np.ndarray             # rad/s, joint velocity
    missing: np.ndarray       # bool, drive sent no (complete) per-tick feedback this tick
    enabled: np.ndarray       # bool, drive reports torque on (CiA 402: Operation Enabled)
    fault: np.ndarray         # bool, drive reports a fault state (CiA 402: Fault or Fault Reaction Active)
    events: DriveEvents       # received since the previous sync() started
    counters: Counters = field(default_factory=Counters)
    tick: int = 0             # number of sync() calls so far
    describe_state: Callable[[int], str] = _no_state
    # bool, the drive's link is up: its liveness signal (CiA 402: heartbeat, 0x1016 on the master) came
    # within its timeout and reports it operational; latched False once lost (None: all True, built here)
    alive: np.ndarray | None = None
    # bool, the drive's per-tick feedback came twice this tick (two devices answering as one: a
    # duplicate node id; once is a glitch, counted in counters.duplicate)
    duplicate: np.ndarray | None = None
    # bool, the drive's feedback to the previous SYNC came after that tick's collect() ended and before
    # this tick's SYNC: q/v of a drive ``missing`` now are that sample, one SYNC old, not older (a real
    # sample of the previous SYNC instant, which dead reckoning moves on from; None: all False, built here)
    late: np.ndarray | None = None
    # rad (joint side), the motor-side encoder's position where the drive has a second one (CiA 402
    # 0x60E4:01 with bus.cia402.feedback dual), else NaN; kept and marked as q is (None: NaN, built here)
    q_motor: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.alive is None:
            self.alive = np.ones(len(self.q), dtype=bool)
        if self.duplicate is None:
            self.duplicate = np.zeros(len(self.q), dtype=bool)
        if self.late is None:
            self.late = np.zeros(len(self.q), dtype=bool)
        if self.q_motor is None:
            self.q_motor = np.full(len(self.q), np.nan)

    @classmethod
    def empty(cls, n: int, describe_event: Callable[[DriveEvent], str] = _no_text,
              describe_state: Callable[[int], str] = _no_state, event_capacity: int | None = None) -> Feedback:
        counters = Counters()
        events = DriveEvents(4 * n if event_capacity is None else event_capacity, describe_event, counters)
        return cls(np.zeros(n), np.zeros(n), np.ones(n, bool), np.zeros(n, bool), np.zeros(n, bool), events,
                   counters, 0, describe_state)
