"""The daemon's life in five phases: start-up, enable, run, stop, shut-down (one method each).

- **Start-up** [non-RT]: model, controller, compiled kernels, log writer, real-time set-up
  (SCHED_FIFO, affinity; refused steps are warnings), command port, gc freeze, buses
  open, drives configured (this arms their heartbeat-consumer timeout: from now on SYNCs must
  come at least every ``heartbeat_consumer_ms``), the pose measured with power off (brakes closed),
  with the exchange check on over 240 paced rounds, each timed.
- **Lock** [non-RT]: the law and a reference from that pose warmed, then memory locked
  (:mod:`.memlock`: the pages touched by then, and new mappings' pages as touched; refused: a
  warning). Done with the brakes closed: the page walk takes tens of ms without a SYNC, which with
  the brakes open would leave the arm on the drives' last torque (and past a drive's SYNC window).
- **Enable** [non-RT]: drives enabled commanding that pose's gravity torque (a drive in Fault stops
  the start unless ``reset_faults``), rounds holding it for the brakes' release time, the pose
  measured again and each round's exchange timed: a p99 of the timed rounds (before enable and
  while the brakes open) above the feedback deadline refuses the motion (:mod:`.exchange_check`:
  the arm held while the brakes close, exit 1).
- **Run** [RT]: the reference from the measured pose (a case, a trajectory file, or hold), warmed
  with the law, then :mod:`.run_loop`: each tick polls the request sources (a
  signal, the duration, the log's health, the command port) and runs :class:`~.tick.ControlTick`.
- **Stop**: a stop request holds the reference with zero velocity until |e1| is within
  ``stop_hold_tolerance``, the drives close their brakes under that torque, the torque ramps to
  zero over ``stop_ramp_s`` (all inside the loop, :mod:`.safety`); a fault zeroes the current
  with quick stop in the same tick (record ``tau = 0``, FLAG_FAULT). Then the port closes and
  the drives are disabled. With a command port a fault does not end the run: the ticks go on in
  FAULT (zero current, logged) until ``reset_faults`` (enable again, hold the measured pose,
  tick numbers go on), ``shutdown`` or a signal.
- **Shut-down**: buses closed, the log finished; exit 0, or RuntimeFault (exit 1) after a fault.

A signal before enable ends the run at once; after, the loop's first tick turns it into a
controlled stop.
"""

from __future__ import annotations

import logging
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stoftsmc_base.errors import DriveError, InputError, RuntimeFault
from stoftsmc_drivers.master import DriveMaster

from .config import Config
from .control.controller import Controller
from .controller_state import row_names
from .exchange_check import brake_holding, exchange_refusal
from .log import CycleLogger
from .loop import check_helper_priority, freeze_gc, hold_cpu_latency, setup_realtime, thaw_gc
from .memlock import forget, lock_touched
from .model import RobotModel
from .reference.choice import reference_config
from .reference.kinds import make_reference
from .run_description import run_config_message
from .run_loop import run_loop
from .safety import Safety, State
from .sdnotify import Notifier
from .startup import CHECK_ROUNDS_BEFORE_ENABLE, FIRST_FEEDBACK_S, SETTLE_ROUNDS, fmt, measured_pose, safety_for, warm
from .warm_up import warm_up_all

__all__ = ["COLLECT_FRACTION", "SETTLE_ROUNDS", "Daemon", "RunReport"]

COLLECT_FRACTION = 0.6       # feedback deadline inside the tick, fraction of h after wake-up
# numba's LLVM: compiles or loads the kernels at start-up; the loop calls the compiled code, never LLVM
START_UP_ONLY = ("libllvmlite",)
log = logging.getLogger(__name__)


@dataclass
class RunReport:
    """What a run did; printed by ``stoftsmc run`` and used by the demo and tests."""

    state: str = "not started"
    cause: str = ""
    reason: str = ""
    ticks: int = 0               # ticks executed (records committed)
    last_tick: int = -1
    overruns: int = 0
    missed: int = 0
    stop_tick: int | None = None  # tick of the first transition out of RUN
    files: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    dropped_records: int = 0
    exit_code: int = 0


class Daemon:
    """One run of the daemon on ``cfg``'s bus. ``master_factory(bus_cfg, h)`` builds the drive master.

    :meth:`run` goes through five phases, each its own method: :meth:`_start_up`, :meth:`_enable`,
    :meth:`_run`, :meth:`_stop` and :meth:`_shut_down`.
    """

    def __init__(self, cfg: Config, *, case: str | None = None, trajectory: str | os.PathLike | None = None,
                 reset_faults: bool = False, duration: float | None = None,
                 log_dir: str | os.PathLike = "logs", rt_priority: int = 50, cpus: set[int] | None = None,
                 lock_memory: bool = True, collect_fraction: float = COLLECT_FRACTION, master_factory=None,
                 cpu_latency_us: int | None = 0, control: str | None = None):
        if cfg.bus is None:
            raise InputError(f"{cfg.source}: bus: the daemon needs a bus section (channels and drives)")
        if case is not None and trajectory is not None:
            raise InputError("--case and --trajectory: name one reference, not both")
        if case is not None and case not in cfg.cases:
            raise InputError(f"--case {case}: not in the config (have {', '.join(cfg.cases)})")
        # motion only when asked: no case and no trajectory -> hold the measured pose
        self.ref_cfg = reference_config(cfg, case, trajectory)
        self.trajectory, self.reset_faults = trajectory, reset_faults
        if duration is not None and not duration > 0:
            raise InputError(f"--duration: expected a positive number of seconds, got {duration!r}")
        self.cfg, self.case, self.duration = cfg, case, duration
        self.log_dir = Path(log_dir)
        self.rt_priority, self.cpus, self.lock_memory = rt_priority, cpus, lock_memory
        check_helper_priority(cfg.realtime.helper_priority, rt_priority, cfg.source)    # before anything starts
        self.cpu_latency_us = cpu_latency_us     # PM QoS while running (None: leave idle states alone)
        if not 0.0 < collect_fraction < 1.0:
            raise InputError(f"--feedback-deadline: expected a fraction of h in (0, 1), got {collect_fraction!r}")
        self.collect_fraction = collect_fraction
        self.master_factory = DriveMaster if master_factory is None else master_factory
        self.report = RunReport()
        self.signal_received: int | None = None
        # the command port (stoftsmc_daemon.port): --control PATH, control.socket, or systemd's fd
        self.control = control or cfg.control.socket or (
            "(systemd)" if os.environ.get("LISTEN_PID") == str(os.getpid()) else None)
        self.port = None
        self.view = None            # the port's and the live view's copy of each tick (port/view.py)
        self.foxglove = None
        # what a run holds, set by the phases (None until then)
        self.model: RobotModel | None = None
        self.ctrl: Controller | None = None
        self.logger: CycleLogger | None = None
        self.master = None
        self.safety: Safety | None = None
        self.notifier: Notifier | None = None
        self.tick = self.ticker = None      # the loop's ControlTick and Ticker, once it started
        self.exchange_ns = np.zeros(0, dtype=np.int64)   # the last start-up rounds' exchanges
        self.exchange_before_ns = self.exchange_ns        # those timed before enable (the exchange check)
        self._pm_qos: int | None = None

    # ------------------------------------------------------------------ signals
    def _on_signal(self, signum, _frame) -> None:
        # Only a flag: the tick acts on it at its next start (no work in a handler).
        if self.signal_received is None:
            self.signal_received = signum

    # ------------------------------------------------------------------ the run
    def run(self) -> RunReport:
        """Run until the duration, a signal or a fault. Raises RuntimeFault after a fault (log closed)."""
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        self.notifier = Notifier()
        fault: str | None = None
        try:
            self._start_up()
            if self.signal_received is None:
                q0 = self._enable()
                self._run(q0)
            else:
                self.safety.stop_now(f"{signal.Signals(self.signal_received).name} during start-up, before the "
                                     f"drives were enabled", 0)
                self.log_transitions(self.safety, self.logger, 0, self.master.feedback.tick)
            if self.safety.state == State.FAULT:
                fault = self.safety.reason
        except DriveError as exc:
            fault = str(exc)
            if self.logger is not None:
                self.logger.event("fault", "drive", fault)
        finally:
            self.notifier.stopping()
            self._stop(fault is not None)
            fault = self._shut_down(fault)
            # only now: a SIGTERM while the log closed must not have ended the process with the file half-written
            for s, h in old.items():
                signal.signal(s, h)
        rep = self.report
        st = State.FAULT if self.safety is None else self.safety.state
        rep.state = "FAULT" if fault else st.name
        rep.reason = fault or ("" if self.safety is None else self.safety.reason)
        rep.exit_code = 1 if fault else 0
        if fault:
            raise RuntimeFault(fault)
        return rep

    def _start_up(self) -> None:
        """[non-RT] Model, controller, compiled kernels, safety machine, log writer, real-time set-up,
        command port and live view, gc frozen, buses open, drives configured, the pose measured with
        power off (brakes closed)."""
        cfg = self.cfg
        self.model = model = RobotModel.of_robot(cfg.robot)
        self.ctrl = ctrl = Controller.from_config(cfg, model)
        warm_up_all()
        self.safety = safety = safety_for(cfg, model)
        try:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--log-dir {self.log_dir}: cannot create ({exc.strerror})") from None
        meta = run_config_message(cfg, ctrl.law_name, cfg.controller.gains, self.case or self._ref_label(),
                                  cfg.seed, None, "daemon")
        self.logger = logger = CycleLogger(self.log_dir, meta, prefix="run", state_rows=row_names(meta["state_block"]),
                                           **cfg.log.logger_options())
        logger.start()
        # memory is locked later, after the warm-ups: the pages present then are the ones the loop runs
        # the helper threads started from here on (port, live view, heartbeat) go below the loop, off its CPU
        for w in setup_realtime(self.rt_priority, self.cpus, lock_memory=False,
                                helper_priority=cfg.realtime.helper_priority):
            self._warn_realtime(w)
        if self.cpu_latency_us is not None:
            self._pm_qos, w = hold_cpu_latency(self.cpu_latency_us)
            if w:
                self._warn_realtime(w)
        # the port and the live view are imported only when configured: a plain run does not load them
        if self.control is not None or cfg.telemetry.foxglove is not None:
            from .port.view import LoopView
            self.view = LoopView(logger.record, safety, ctrl.law_name, cfg.controller.gains, logger.event)
        if cfg.telemetry.foxglove is not None:     # the live view: its own thread, fed by the view
            from .telemetry import Foxglove, tee_events
            self.foxglove = Foxglove(cfg.telemetry.foxglove, self.view, model.joint_names)
            tee_events(logger, self.foxglove)
        if self.control is not None:      # socket bound and planner warm before the drives' timers run
            from .port.attach import Port
            self.port = Port(cfg, model, self.view, None if self.control == "(systemd)" else self.control)
            for w in self.port.warnings:
                logger.event("warning", "control", w, tick=0, t=0.0)
        freeze_gc()
        self.master = master = self.master_factory(cfg.bus, cfg.h)
        master.open()
        master.configure()
        if self.signal_received is None:         # power off, brakes closed
            checked = cfg.safety.start_exchange_check
            self._pose_rounds(SETTLE_ROUNDS + (CHECK_ROUNDS_BEFORE_ENABLE if checked else 0), paced=checked)
            self.exchange_before_ns = self.exchange_ns[SETTLE_ROUNDS:]

    def _enable(self) -> np.ndarray:
        """[non-RT] Enable commanding the measured pose's gravity torque, hold it while the brakes open,
        measure the pose (rad, returned) and the exchange; refuse the motion if the exchange's p99 is
        above the feedback deadline (the arm held while the brakes close, DriveError)."""
        cfg, master, model = self.cfg, self.master, self.model
        if self.lock_memory:
            self._lock_memory(master.feedback.q.copy())
        master.enable(reset_faults=self.reset_faults, hold=model.gravity(master.feedback.q))
        # torque holds the pose while each drive opens its brake (bus.brake.release_s)
        release = max(cfg.bus.brake.ticks(cfg.h)[1])
        q0 = self._pose_rounds(release + SETTLE_ROUNDS, paced=True, enabled=True)
        refusal = None if self.signal_received is not None or not cfg.safety.start_exchange_check else \
            exchange_refusal(self.exchange_before_ns, self.exchange_ns[SETTLE_ROUNDS:], self.collect_fraction, cfg.h)
        if refusal is not None:
            # hold the pose while the drives close their brakes, then the fault path's zero current
            brake_holding(master, model, max(cfg.bus.brake.ticks(cfg.h)[0]) + SETTLE_ROUNDS, cfg.h,
                          max(FIRST_FEEDBACK_S, 10 * cfg.h))
            raise DriveError(refusal)
        return q0

    def _lock_memory(self, q: np.ndarray) -> None:
        """[non-RT, brakes closed] The law and a reference from the pose ``q`` warmed, then the pages
        touched locked: the loop's pages are present by then. The run's own reference (from the pose
        measured once the brakes are open) and its warm-up add a few pages, locked as touched only
        where a mapping is new (MCL_FUTURE)."""
        ref = make_reference(self.ref_cfg, q, model=self.model, h=self.cfg.h, duration=self.duration)
        warm(self.ctrl, ref, q, self.cfg.h)
        self.ctrl.reset(q)
        forget(START_UP_ONLY)
        for w in lock_touched():
            self._warn_realtime(w)

    def _run(self, q0: np.ndarray) -> None:
        """The reference from the measured pose ``q0``, the law reset there, READY, then the tick loop
        until it ends (again after each command port's ``reset_faults`` from FAULT)."""
        cfg, master, ctrl, logger = self.cfg, self.master, self.ctrl, self.logger
        ref = make_reference(self.ref_cfg, q0, model=self.model, h=cfg.h, duration=self.duration)
        if self.port is not None:
            ref = self.port.attach(ref, ctrl)
        warm(ctrl, ref, q0, cfg.h)       # memory was locked before enable (_lock_memory)
        ctrl.reset(q0)
        brakes = "brakes open" if self.signal_received is None else "brakes opening (signal)"
        logger.event("info", "state", f"RUN: drives enabled, {brakes}, measured pose {fmt(q0)} rad, "
                     f"reference {self._ref_label()}", tick=0, t=0.0,
                     data={"state": "RUN", "sync": master.feedback.tick})
        self.notifier.ready(f"reference {self._ref_label()}")
        master.set_cyclic(True)       # from here sync() heartbeats: no other thread in the loop
        if self.port is not None:
            self.port.start()
        if self.foxglove is not None:
            self.foxglove.start()
        k0 = 0
        while True:
            try:
                again = run_loop(self, master, ctrl, ref, self.safety, logger, self.notifier, k0)
            finally:
                master.set_cyclic(False)
            if not again:
                break
            # a command port's reset_faults from FAULT: the enable sequence again, then hold
            k0 = self.report.last_tick + 1
            self._recover(k0)
            master.set_cyclic(True)

    def _warn_realtime(self, text: str) -> None:
        """A refused real-time step: into the report, on stderr and in the log (tick 0)."""
        self.report.warnings.append(text)
        log.warning("stoftsmc run: warning: %s", text)
        self.logger.event("warning", "realtime", text, tick=0, t=0.0)

    def _ref_label(self) -> str:
        if self.case is not None:
            return f"case {self.case}"
        return f"trajectory {self.trajectory}" if self.trajectory is not None else "hold (no case or trajectory named)"

    def _pose_rounds(self, rounds: int, paced: bool = False, enabled: bool = False) -> np.ndarray:
        """:func:`~.startup.measured_pose` on this run's master; keeps the rounds' exchange times."""
        q, self.exchange_ns = measured_pose(self.master, self.model, self.cfg, rounds, paced, enabled,
                                            stopped=lambda: self.signal_received is not None)
        return q

    def _recover(self, k0: int) -> None:
        """[non-RT] reset_faults from FAULT: fault reset and enable commanding gravity torque, the brakes
        open under it, the pose measured, a new safety machine, the law reset, hold the pose from tick k0."""
        master, model, view = self.master, self.model, self.view
        who, view.reset_request = view.reset_request, None
        master.enable(reset_faults=True, hold=model.gravity(master.feedback.q))
        release = max(self.cfg.bus.brake.ticks(self.cfg.h)[1])
        q0 = self._pose_rounds(release + SETTLE_ROUNDS, paced=True, enabled=True)
        self.safety = view.safety = safety_for(self.cfg, model)
        self.ctrl.reset(q0)
        self.port.hold_at(q0, k0)
        self.logger.event("info", "state", f"RUN: {who}: drives enabled, brakes open, measured pose {fmt(q0)} "
                          "rad, holding", tick=k0, data={"state": "RUN", "sync": master.feedback.tick})

    def log_transitions(self, safety: Safety, logger, logged: int, sync: int) -> int:
        """[non-RT, once per transition] One event per new state-machine transition.

        ``data.sync`` is the number of SYNCs sent so far (the simulated drive's tick + 1).
        """
        for tick, state, cause, reason in safety.history[logged:]:
            level = "fault" if state == State.FAULT else "info"
            logger.event(level, "state", f"{state.name}: {reason}", tick=tick,
                         data={"state": state.name, "cause": cause.name, "sync": sync})
            if self.report.stop_tick is None:
                self.report.stop_tick = tick
        return len(safety.history)

    # ------------------------------------------------------------------ stop and shut-down [non-RT]
    def _stop(self, faulted: bool) -> None:
        """The clients' and the drives' stop: the port and the live view closed (no request reaches
        the drives now), then after a fault zero current with quick stop (their brakes close), then
        disable. Nothing for the drives to do before the buses opened."""
        try:
            if self.port is not None:
                self.port.close()
            if self.foxglove is not None:
                self.foxglove.close()
        finally:
            self._stop_drives(faulted)

    def _stop_drives(self, faulted: bool) -> None:
        master = self.master
        if master is None:
            return
        try:
            if faulted or (self.safety is not None and self.safety.state == State.FAULT):
                try:
                    master.zero_and_quick_stop()
                    master.collect(time.monotonic_ns() + int(max(0.05, 10 * self.cfg.h) * 1e9))
                except DriveError:
                    pass
            if master.buses:
                master.disable(timeout=1.0)
        except DriveError as exc:
            log.warning("stoftsmc run: warning: disable: %s", exc)
            self.report.warnings.append(f"disable: {exc}")

    def _shut_down(self, fault: str | None) -> str | None:
        """Close what start-up opened: the buses, the PM QoS request, the log (last: it records
        everything before). Returns the fault, or the log's if closing it failed."""
        rep = self.report
        if self.master is not None:
            self.master.close()
        if self._pm_qos is not None:
            os.close(self._pm_qos)          # the request ends with the run
        thaw_gc()
        if self.logger is not None:
            rep.dropped_records = self.logger.dropped
            try:
                rep.files = self.logger.close()
            except RuntimeFault as exc:
                fault = fault or str(exc)
        self.notifier.close()
        return fault
