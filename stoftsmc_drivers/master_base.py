"""The drive-master contract the daemon programs against, independent of the drive protocol.

A protocol module (``cia402/drive_master.py`` today; ODrive CANSimple, MIT mode or
RMD-X tomorrow) subclasses :class:`DriveMasterBase` and supplies the protocol
hooks; this base owns what every protocol shares: the buses, the per-joint
scaling, the preallocated :class:`Feedback` (protocol-neutral: position,
velocity, enabled/fault per joint, drive events with the protocol's code
inside), the receive loop with its deadline, bad-frame counting and
idempotent close. Methods are marked **[RT]** (called every tick: they work in
preallocated buffers and frames; the built-in bus and SocketCAN hand a data frame
over as its identifier and payload, where python-can's ``recv()`` makes one
``Message`` per received frame, freed at once, as it still does on the other
buses) or **[non-RT]** (start-up / shut-down, may block for seconds).

Physical meaning of the life cycle (as ros2_control's lifecycle states):
after ``open()`` the master can talk; after ``configure()`` drives are set up
and exchanging PDOs, power off; after ``enable()`` torque is live; after
``disable()`` power is off again (brakes on); ``close()`` releases the buses.
"""

from __future__ import annotations

import select
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import cast

import can
import numpy as np

from stoftsmc_base.errors import DriveError

from .bus_config import BusConfig
from .buses import close_buses, fileno_or_none, frame_drain, open_buses, send_frames
from .feedback import Counters, DriveEvent, DriveEvents, EventKind, Feedback
from .framespec import FrameSpec
from .units import JointScaling

# The contract's types are re-exported with the base class.
__all__ = ["Counters", "DriveEvent", "DriveEvents", "DriveMasterBase", "EventKind", "Feedback"]


class DriveMasterBase(ABC):
    """Common machinery of a CAN drive master for ``len(bus_cfg.drives)`` joints (see module doc)."""

    def __init__(self, bus_cfg: BusConfig, h: float):
        if bus_cfg is None:
            raise DriveError("bus: the config has no bus section; the daemon needs one to reach the drives")
        self.cfg = bus_cfg
        self.h = float(h)
        self.n = len(bus_cfg.drives)
        self.scaling = tuple(JointScaling.from_drive(d) for d in bus_cfg.drives)
        self.feedback = Feedback.empty(self.n, self._describe_event, self._describe_state)
        self.current = np.zeros(self.n)           # A, returned by write()
        self.buses: dict[str, can.BusABC] = {}
        self._bus_list: list[can.BusABC] = []
        self._drains: list[Callable[[], int]] = []     # per bus: hand its queued frames to the hooks
        self._fds: list[int] | None = None
        self._closed = False

    # ------------------------------------------------------------------ life cycle [non-RT]
    def open(self) -> None:
        """[non-RT] Open one python-can bus per channel. Raises DriveError naming a channel that fails."""
        if self.buses:
            return
        self._closed = False
        self.buses = open_buses(self.cfg)
        self._bus_list = [self.buses[c.name] for c in self.cfg.channels]
        self._drains = [frame_drain(b, self._data_handler(b), self._frame_handler(b)) for b in self._bus_list]
        fds = [fileno_or_none(b) for b in self._bus_list]
        self._fds = None if None in fds else cast("list[int]", fds)

    def close(self) -> None:
        """[non-RT] Say goodbye on the bus if possible and release every bus. Idempotent, never raises."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.buses:
                self._goodbye()
        except Exception:
            pass
        close_buses(self.buses)
        self._bus_list = []
        self._drains = []

    def __enter__(self) -> DriveMasterBase:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ receive loop [RT]
    def _poll(self, deadline_ns: int, until_done: bool = True) -> None:
        """Hand every received frame to ``_on_data`` / ``_on_frame`` until ``_tick_complete()`` or the deadline.

        With ``until_done=False`` only drains what is already queued. Uses
        select() over the buses' sockets where they have one, else polls
        (python-can ``virtual``).
        """
        drains = self._drains
        while True:
            got = False
            for drain in drains:
                if drain():
                    got = True
            if until_done and self._tick_complete():
                return
            remaining = deadline_ns - time.monotonic_ns()
            if remaining <= 0 or (not until_done and not got):
                return
            if got:
                continue
            if self._fds is not None:
                select.select(self._fds, (), (), remaining * 1e-9)
            else:
                time.sleep(min(remaining * 1e-9, 50e-6))

    def _data_handler(self, bus: can.BusABC) -> Callable[[int, bytes | bytearray], None]:
        # looked up per frame, not bound once: a test may replace the hook on a running master
        return lambda cob, data: self._on_data(bus, cob, data)

    def _frame_handler(self, bus: can.BusABC) -> Callable[[can.Message], None]:
        return lambda msg: self._on_frame(bus, msg)

    def _send(self, bus: can.BusABC, msg: can.Message) -> None:
        try:
            bus.send(msg)
        except (can.CanError, OSError) as exc:
            raise DriveError(f"bus {bus.channel_info}: send of 0x{msg.arbitration_id:03X} failed: {exc}") from exc

    def _send_many(self, bus: can.BusABC, msgs: list[can.Message]) -> None:
        """Like ``_send`` for several frames in order (one batch where the bus offers it)."""
        try:
            send_frames(bus, msgs)
        except (can.CanError, OSError) as exc:
            raise DriveError(f"bus {bus.channel_info}: send of {len(msgs)} frames failed: {exc}") from exc

    # ------------------------------------------------------------------ protocol hooks
    @classmethod
    @abstractmethod
    def tick_frames(cls, bus_cfg: BusConfig, channel: str) -> list[FrameSpec]:
        """Every frame each tick puts on ``channel`` (sent and received), for the bus-load model."""

    @classmethod
    def event_frames(cls, bus_cfg: BusConfig, channel: str) -> list[tuple[FrameSpec, str]]:
        """Frames sent only on an event (e.g. a statusword change), with a description; not per tick.

        The bus-load model lists them apart from :meth:`tick_frames`. Default: none.
        """
        return []

    @abstractmethod
    def _on_frame(self, bus: can.BusABC, msg: can.Message) -> None:
        """[RT] Decode one received frame into the feedback / counters; never raises on bad input."""

    def _on_data(self, bus: can.BusABC, cob: int, data: bytes | bytearray) -> None:
        """[RT] One received data frame with a standard identifier, as the bus hands it over without a
        ``can.Message`` (:func:`~.buses.frame_drain`). Default: built into one for :meth:`_on_frame`; a
        protocol overrides this to decode it directly."""
        self._on_frame(bus, can.Message(arbitration_id=cob, data=data, is_extended_id=False, check=False))

    @abstractmethod
    def _tick_complete(self) -> bool:
        """[RT] True when every drive has delivered this tick's feedback."""

    def _describe_event(self, e: DriveEvent) -> str:
        """[non-RT] One event in the protocol's words (e.g. "EMCY from joint 2 ...: 0x4310 ...")."""
        return repr(e)

    def _describe_state(self, j: int) -> str:
        """[non-RT] Drive j's last reported state in the protocol's words (e.g. "Fault, statusword 0x0218")."""
        return "state unknown"

    def _goodbye(self) -> None:
        """[non-RT] Protocol-specific last words on close() (e.g. NMT reset); default none."""

    # ------------------------------------------------------------------ the daemon's API
    @abstractmethod
    def configure(self) -> None:
        """[non-RT] Set every drive up (may take seconds). Raises DriveError naming node and object."""

    @abstractmethod
    def enable(self, timeout: float = 2.0, *, reset_faults: bool = False, hold: np.ndarray | None = None) -> None:
        """[non-RT] Bring every drive to torque-on, applying ``hold`` (N·m, (n,); default zero) from then on.

        Faults latch: a drive in its fault state raises ``FaultLatched`` unless
        ``reset_faults``. DriveError names the node and state on failure.
        """

    def set_cyclic(self, on: bool) -> None:
        """[non-RT] The cyclic loop starts (``on``) or ended: periodic duties the protocol has outside
        sync() (CiA 301: the master's heartbeat) run on a thread of their own only outside the loop,
        so the real-time loop shares the interpreter with no other thread. Default: nothing to do."""

    def engage_brakes(self) -> None:
        """[RT-safe] Leave torque-on the controlled way from the next write(): each drive closes its
        holding brake, applies the written torque until the brake holds, then switches torque off."""
        raise NotImplementedError(f"{type(self).__name__}: no brake control")

    @abstractmethod
    def sync(self, periods: int = 1) -> None:
        """[RT] Start a tick: sample point on every channel; ``periods`` since the last one (> 1 after skipped ticks)."""

    @abstractmethod
    def collect(self, deadline_ns: int) -> Feedback:
        """[RT] Feedback of this tick, waiting at most until ``deadline_ns`` (time.monotonic_ns())."""

    @abstractmethod
    def write(self, tau: np.ndarray) -> np.ndarray:
        """[RT] Command joint torques (N·m, (n,)); returns the commanded motor current (A, (n,))."""

    @abstractmethod
    def zero_and_quick_stop(self) -> None:
        """[RT-safe] Zero torque and quick stop on every drive, effective immediately."""

    @abstractmethod
    def disable(self, timeout: float = 2.0) -> None:
        """[non-RT] Torque off on every drive (brakes on)."""
