"""An in-process drive master for the tick and daemon tests: the base contract, no bus.

``FakeMaster(bus_cfg, h)`` has the signature of ``DriveMaster`` (pass it as the daemon's
``master_factory``). The arm it reports stands still at ``q0`` unless a test script says
otherwise; ``script[sync_index]`` (the far side's tick: 0 for the first sync) is a list of
actions run in that tick's ``collect()``:

``("missing", joint)``            the joint's feedback misses this tick
``("late", joint, q, v)``         it misses this tick, and its answer to the previous SYNC came late: q, v
``("event", joint, kind, code)``  a drive event (kind: :class:`EventKind`)
``("disable", joint)``            the drive reports it is no longer enabled
``("q", joint, value)``           the joint's position from now on (rad)
``("v", joint, value)``           the joint's reported velocity from now on (rad/s; the position stays)
``("raise", text)``               collect() raises DriveError(text)
``("slow", seconds)``             collect() answers that much later (a slow exchange)

:class:`PlantMaster` closes the loop: a simulated arm (``stoftsmc_daemon.plant.Plant``) behind
the same five methods, with the simulated drive's timing, and the stale ticks a test names.

Per-tick methods allocate nothing of their own on a tick without actions (tests/test_tick.py).
Not a test module (pytest does not collect it).
"""

from __future__ import annotations

import time

import numpy as np

from stoftsmc_base.errors import DriveError
from stoftsmc_drivers.master_base import Feedback


class FakeMaster:
    def __init__(self, bus_cfg, h: float, *, q0=None, script: dict | None = None, n: int = 6):
        self.cfg, self.h, self.n = bus_cfg, h, n
        self.feedback = Feedback.empty(n, describe_event=lambda e: f"fake event 0x{e.code:04X} from joint {e.joint}",
                                       describe_state=lambda j: f"fake drive {j} state")
        self.q = np.zeros(n) if q0 is None else np.array(q0, dtype=float)
        self.v = np.zeros(n)
        self.current = np.zeros(n)
        self.script = script or {}
        self.buses = {}
        self.written: list[np.ndarray] = []      # every torque written, when ``keep_writes``
        self.keep_writes = True
        self.quick_stops: list[int] = []         # sync index of each zero_and_quick_stop()
        self.calls: list[str] = []

    # life cycle [non-RT]
    def open(self):
        self.buses = {"fake": None}
        self.calls.append("open")

    def configure(self):
        self.calls.append("configure")

    def enable(self, timeout: float = 2.0, *, reset_faults: bool = False, hold=None):
        self.feedback.enabled[:] = True
        self.calls.append("enable")

    def engage_brakes(self):
        self.calls.append("engage_brakes")

    def set_cyclic(self, on: bool):
        self.calls.append(f"cyclic {on}")

    def disable(self, timeout: float = 2.0):
        self.feedback.enabled[:] = False
        self.calls.append("disable")

    def close(self):
        self.buses = {}
        self.calls.append("close")

    # per tick [RT]
    def sync(self, periods: int = 1):
        fb = self.feedback
        fb.events.clear()
        fb.late[:] = False
        fb.tick += 1

    def collect(self, deadline_ns: int) -> Feedback:
        fb = self.feedback
        fb.missing[:] = False
        late = []
        for action in self.script.get(fb.tick - 1, ()):
            what = action[0]
            if what == "missing":
                fb.missing[action[1]] = True
            elif what == "late":
                fb.missing[action[1]] = fb.late[action[1]] = True
                late.append(action[1:])
            elif what == "event":
                fb.events.add(action[1], action[2], action[3])
            elif what == "disable":
                fb.enabled[action[1]] = False
            elif what == "q":
                self.q[action[1]] = action[2]
            elif what == "v":
                self.v[action[1]] = action[2]
            elif what == "raise":
                raise DriveError(action[1])
            elif what == "slow":
                time.sleep(action[1])
        np.copyto(fb.q, self.q)
        np.copyto(fb.v, self.v)
        for j, q, v in late:
            fb.q[j], fb.v[j] = q, v
        return fb

    def write(self, tau: np.ndarray) -> np.ndarray:
        np.copyto(self.current, tau)
        if self.keep_writes:
            self.written.append(np.array(tau))
        return self.current

    def zero_and_quick_stop(self):
        self.current[:] = 0.0
        self.quick_stops.append(self.feedback.tick - 1)
        self.sync()


class PlantMaster(FakeMaster):
    """A FakeMaster whose arm is ``plant`` (reset at ``q0``), timed like the simulated drive.

    At each SYNC (``sync(periods)``): the drives held their setpoint through the ``periods − 1``
    periods without a SYNC (the arm moves under it), then latch the setpoint written since the
    last SYNC and the arm moves one more period (stoftsmc_drivers/sim/drive.py's ``_advance``/``_hold``;
    the plant's own actuation delay is the CSx one). ``stale``: the loop ticks ``k`` (the
    ``k`` passed to :meth:`at_tick`) whose feedback misses its deadline on every joint (the
    master keeps the last values, as the CiA 402 master does).
    """

    def __init__(self, bus_cfg, h: float, plant, q0, *, stale=(), hold=None):
        super().__init__(bus_cfg, h, q0=q0)
        self.plant = plant
        plant.reset(np.array(q0, dtype=float))
        n = self.n
        self.latched = np.zeros(n) if hold is None else np.array(hold, dtype=float)
        self.pending = self.latched.copy()
        self.stale = set(stale)
        self.k = -1
        self.keep_writes = False
        self.feedback.enabled[:] = True
        self.q_true, self.v_true = np.array(plant.q), np.array(plant.v)
        q, v = plant.measure()
        np.copyto(self.q, q)
        np.copyto(self.v, v)

    def at_tick(self, k: int) -> None:
        self.k = k

    def sync(self, periods: int = 1):
        super().sync(periods)
        plant = self.plant
        for _ in range(periods - 1):
            plant.step(self.latched)
        np.copyto(self.latched, self.pending)
        plant.step(self.latched)
        self.q_true[:], self.v_true[:] = plant.q, plant.v
        q, v = plant.measure()
        np.copyto(self.q, q)
        np.copyto(self.v, v)

    def collect(self, deadline_ns: int):
        fb = self.feedback
        fb.missing[:] = self.k in self.stale
        if not fb.missing.any():
            np.copyto(fb.q, self.q)
            np.copyto(fb.v, self.v)
        return fb

    def write(self, tau):
        np.copyto(self.pending, tau)
        np.copyto(self.current, tau)
        return self.current
