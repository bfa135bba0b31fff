"""The daemon's life: bring the drives up, run read → update → write at 1/h, stop safely.

Order of start-up (each step non-RT, before the drives' heartbeat consumer is armed
unless said otherwise): model, controller, compiled kernels, log writer, real-time
set-up (SCHED_FIFO, affinity, mlockall; refused steps are warnings), gc freeze,
buses open, drives configured (this arms their heartbeat-consumer timeout: from now
on the loop must SYNC at least every ``heartbeat_consumer_ms``; and the master's
consumer of the drives' heartbeats), the pose measured with power off (brakes
closed), drives enabled commanding that pose's gravity torque (a drive in Fault
stops the start unless ``reset_faults``), SYNC rounds holding the pose with gravity
torque for the brakes' release time (the drives open their brakes once torque holds),
the pose measured again (and each round's exchange timed: a p99 above the feedback deadline
refuses the motion, the arm held while the brakes close, exit 1), reference built from it (a case, a trajectory file, or
hold when none is named), loop. A signal before enable: shut down; after: the
loop's first tick turns it into a controlled stop.

One tick k (deadline t0 + k·h; see :mod:`.loop` for skipping): wake, turn a signal
or the end of ``duration`` into a stop request, then :class:`~.tick.ControlTick`
(sync/collect → safety → law → ramp → write → record; its module lists the record flags).

Fault (any :mod:`.safety` check): zero current and quick stop in the same tick (the
drives close their brakes), the record carries ``tau = 0`` and FLAG_FAULT, then
disable, finish the log, raise RuntimeFault (exit 1). With a command port
(:mod:`.port`) the daemon stays up in FAULT instead: every tick SYNCs, commands zero
current with quick stop and is logged, until an operator's ``reset_faults`` (fault
reset, enable under gravity torque, the brakes open, hold the measured pose; tick
numbers go on), ``shutdown`` or a signal (then exit 1 as above). Stop request (SIGTERM/SIGINT,
or ``duration`` reached): hold the reference where it is with zero velocity until
|e1| is within ``stop_hold_tolerance``, let the drives close their brakes under that
torque (``bus.brake.engage_s``), ramp the torque to zero over ``stop_ramp_s``,
disable, finish the log, exit 0.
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

from .config import Config
from .exchange_check import brake_holding, exchange_refusal
from .log.logger import STOP_STATUSES
from .log.resume import StateCopier
from .log.runconfig import run_config_message
from .loop import Ticker, freeze_gc, hold_cpu_latency, setup_realtime, thaw_gc
from .safety import Safety, State
from .sdnotify import Notifier
from .tick import ControlTick

COLLECT_FRACTION = 0.6       # feedback deadline inside the tick, fraction of h after wake-up
FIRST_FEEDBACK_S = 0.5       # s, wait for each start-up feedback sample (measured pose)
log = logging.getLogger(__name__)

SETTLE_ROUNDS = 3            # start-up SYNC rounds before the loop (see Daemon._measured_pose)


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
    """One run of the daemon on ``cfg``'s bus. ``master_factory(bus_cfg, h)`` builds the drive master."""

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
        from .reference.choice import reference_config
        # motion only when asked: no case and no trajectory -> hold the measured pose
        self.ref_cfg = reference_config(cfg, case, trajectory)
        self.trajectory, self.reset_faults = trajectory, reset_faults
        if duration is not None and not duration > 0:
            raise InputError(f"--duration: expected a positive number of seconds, got {duration!r}")
        self.cfg, self.case, self.duration = cfg, case, duration
        self.log_dir = Path(log_dir)
        self.rt_priority, self.cpus, self.lock_memory = rt_priority, cpus, lock_memory
        self.cpu_latency_us = cpu_latency_us     # PM QoS while running (None: leave idle states alone)
        if not 0.0 < collect_fraction < 1.0:
            raise InputError(f"--feedback-deadline: expected a fraction of h in (0, 1), got {collect_fraction!r}")
        self.collect_fraction = collect_fraction
        if master_factory is None:
            from stoftsmc_drivers.master import DriveMaster as master_factory
        self.master_factory = master_factory
        self.report = RunReport()
        self._signal: int | None = None
        # the command port (stoftsmc_daemon.port): --control PATH, control.socket, or systemd's fd
        self.control = control or cfg.control.socket or (
            "(systemd)" if os.environ.get("LISTEN_PID") == str(os.getpid()) else None)
        self.port = None
        self.view = None            # the port's and the live view's copy of each tick (port/view.py)
        self.foxglove = None

    # ------------------------------------------------------------------ signals
    def _on_signal(self, signum, _frame) -> None:
        # Only a flag: the tick acts on it at its next start (no work in a handler).
        if self._signal is None:
            self._signal = signum

    # ------------------------------------------------------------------ the run
    def run(self) -> RunReport:
        """Run until the duration, a signal or a fault. Raises RuntimeFault after a fault (log closed)."""
        from .control import law_kernels
        from .control.controller import Controller
        from .dead_reckoning import warm_up as warm_up_dead_reckoning
        from .log import CycleLogger
        from .model import RobotModel
        from .reference.kinds import make_reference
        from .safety_kernels import warm_up as warm_up_checks

        cfg, rep = self.cfg, self.report
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        logger = master = pm_qos = None
        notifier = Notifier()
        fault: str | None = None
        try:
            model = RobotModel.of_robot(cfg.robot)
            ctrl = Controller.from_config(cfg, model)
            law_kernels.warm_up()
            warm_up_checks()
            warm_up_dead_reckoning()
            self.safety = safety = self._safety(model)
            try:
                self.log_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise InputError(f"--log-dir {self.log_dir}: cannot create ({exc.strerror})") from None
            meta = run_config_message(cfg, ctrl.law_name, cfg.controller.gains, self.case or self._ref_label(),
                                      cfg.seed, None, "daemon")
            logger = CycleLogger(self.log_dir, meta, prefix="run", **cfg.log.logger_options())
            logger.start()
            rep.warnings = setup_realtime(self.rt_priority, self.cpus, self.lock_memory)
            if self.cpu_latency_us is not None:
                pm_qos, w = hold_cpu_latency(self.cpu_latency_us)
                if w:
                    rep.warnings.append(w)
            for w in rep.warnings:
                log.warning("stoftsmc run: warning: %s", w)
                logger.event("warning", "realtime", w, tick=0, t=0.0)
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
            master = self.master_factory(cfg.bus, cfg.h)
            master.open()
            master.configure()
            if self._signal is None:
                q_off = self._measured_pose(master, model, SETTLE_ROUNDS)     # power off, brakes closed
            if self._signal is None:
                master.enable(reset_faults=self.reset_faults, hold=model.gravity(q_off))
                # torque holds the pose while each drive opens its brake (bus.brake.release_s)
                release = max(cfg.bus.brake.ticks(cfg.h)[1])
                q0 = self._measured_pose(master, model, release + SETTLE_ROUNDS, paced=True)
                refusal = None if self._signal is not None or not cfg.safety.start_exchange_check else \
                    exchange_refusal(self.exchange_ns[SETTLE_ROUNDS:], self.collect_fraction, cfg.h)
                if refusal is not None:
                    # hold the pose while the drives close their brakes, then the fault path's zero current
                    brake_holding(master, model, max(cfg.bus.brake.ticks(cfg.h)[0]) + SETTLE_ROUNDS, cfg.h,
                                  max(FIRST_FEEDBACK_S, 10 * cfg.h))
                    raise DriveError(refusal)
                ref = make_reference(self.ref_cfg, q0, model=model, h=cfg.h, duration=self.duration)
                if self.port is not None:
                    ref = self.port.attach(ref)
                _warm(ctrl, ref, q0, cfg.h)
                ctrl.reset(q0)
                brakes = "brakes open" if self._signal is None else "brakes opening (signal)"
                logger.event("info", "state", f"RUN: drives enabled, {brakes}, measured pose {_fmt(q0)} rad, "
                             f"reference {self._ref_label()}", tick=0, t=0.0,
                             data={"state": "RUN", "sync": master.feedback.tick})
                notifier.ready(f"reference {self._ref_label()}")
                master.set_cyclic(True)       # from here sync() heartbeats: no other thread in the loop
                if self.port is not None:
                    self.port.start()
                if self.foxglove is not None:
                    self.foxglove.start()
                k0 = 0
                while True:
                    try:
                        again = self._loop(master, ctrl, ref, safety, logger, notifier, k0)
                    finally:
                        master.set_cyclic(False)
                    if not again:
                        break
                    # a command port's reset_faults from FAULT: the enable sequence again, then hold
                    k0 = self.report.last_tick + 1
                    safety = self._recover(master, model, ctrl, logger, k0)
                    master.set_cyclic(True)
            else:
                safety.stop_now(f"{signal.Signals(self._signal).name} during start-up, before the drives were "
                                f"enabled", 0)
                self._log_transitions(safety, logger, 0, master.feedback.tick)
            if safety.state == State.FAULT:
                fault = safety.reason
        except DriveError as exc:
            fault = str(exc)
            if logger is not None:
                logger.event("fault", "drive", fault)
        finally:
            notifier.stopping()
            if self.port is not None:
                self.port.close()
            if self.foxglove is not None:
                self.foxglove.close()
            self._shut_down(master, fault is not None)
            if pm_qos is not None:
                os.close(pm_qos)          # the request ends with the run
            thaw_gc()
            if logger is not None:
                rep.dropped_records = logger.dropped
                try:
                    rep.files = logger.close()
                except RuntimeFault as exc:
                    fault = fault or str(exc)
            # only now: a SIGTERM while the log closes must not end the process with the file half-written
            for s, h in old.items():
                signal.signal(s, h)
            notifier.close()
        st = self.safety.state if hasattr(self, "safety") else State.FAULT
        rep.state = "FAULT" if fault else st.name
        rep.reason = fault or (self.safety.reason if hasattr(self, "safety") else "")
        rep.exit_code = 1 if fault else 0
        if fault:
            raise RuntimeFault(fault)
        return rep

    def _ref_label(self) -> str:
        if self.case is not None:
            return f"case {self.case}"
        return f"trajectory {self.trajectory}" if self.trajectory is not None else "hold (no case or trajectory named)"

    def _safety(self, model) -> Safety:
        cfg = self.cfg
        r, s, h = cfg.robot, cfg.safety, cfg.h
        # BRAKE phase: until every drive has left torque-on (its brake holds); at most twice the
        # slowest brake's engage time plus 10 ticks (a SYNC lost on the way, the statusword's delay)
        brake_ticks = 2 * max(cfg.bus.brake.ticks(h)[0]) + 10
        return Safety(r.soft_lower if r.soft_lower is not None else model.lower,
                      r.soft_upper if r.soft_upper is not None else model.upper,
                      r.velocity_limit if r.velocity_limit is not None else model.velocity_limit,
                      missing_ticks=s.feedback_missing_ticks, overrun_ticks=s.overrun_ticks,
                      ramp_ticks=int(round(s.stop_ramp_s / h)), hold_tolerance=s.stop_hold_tolerance,
                      hold_max_ticks=int(round(s.stop_hold_max_s / h)), brake_ticks=brake_ticks)

    def _measured_pose(self, master, model, rounds: int, paced: bool = False) -> np.ndarray:
        """[non-RT] ``rounds`` SYNC/feedback rounds, each commanding g(q) of the pose just measured (rad).

        Before enable the torque is not applied (the brakes hold); after enable it holds
        the arm while the brakes open (``paced``: one round per h, the brakes' time is
        wall-clock on a real drive). Several rounds rather than one: the first exchanges
        pay first-call costs on the far side (a simulated drive's plant); the loop should
        not. A drive without feedback, lost, faulted or (after enable) not enabled, or a
        non-finite pose, stops the start with a DriveError naming it.
        """
        fb = master.feedback
        # the master's heartbeat goes out with each SYNC: never wait past a third of the drives' consumer time
        wait_s = min(max(FIRST_FEEDBACK_S, 10 * self.cfg.h), self.cfg.bus.heartbeat_consumer_ms / 3000.0)
        wait_ns = int(wait_s * 1e9)
        self.exchange_ns = exchange = np.zeros(rounds, dtype=np.int64)
        # A lost answer is what a real bus does now and then: as in the loop, a drive stops the
        # start only after safety.feedback_missing_ticks rounds in a row without feedback.
        missing_limit = self.cfg.safety.feedback_missing_ticks
        misses = np.zeros(len(fb.q), dtype=np.int64)
        for r in range(rounds):
            t0 = time.monotonic()
            t_sync = time.monotonic_ns()
            master.sync()
            master.collect(t_sync + wait_ns)
            exchange[r] = time.monotonic_ns() - t_sync
            if self._signal is not None:
                break       # the loop's first tick stops (brakes still closing: it holds first)
            misses = np.where(fb.missing, misses + 1, 0)
            for j in range(len(fb.q)):
                what = ("no feedback" if misses[j] >= missing_limit else "lost" if not fb.alive[j] else
                        "reports a fault" if paced and fb.fault[j] else "left its enabled state" if paced and not fb.enabled[j]
                        else "")
                if what:
                    raise DriveError(f"joint {j + 1} {what} during start-up: {fb.describe_state(j)}")
            if not np.all(np.isfinite(fb.q)):
                raise DriveError(f"non-finite start pose {_fmt(fb.q)} rad")
            master.write(model.gravity(fb.q))       # a joint missing this round: its last sample
            if paced:
                time.sleep(max(0.0, self.cfg.h - (time.monotonic() - t0)))
        return fb.q.copy()

    # ------------------------------------------------------------------ the tick loop [RT]
    def _loop(self, master, ctrl, ref, safety: Safety, logger, notifier: Notifier, k0: int = 0) -> bool:
        """[RT] Wake at each deadline, turn the request sources (signal, duration, log health, the command
        port's shutdown) into a stop request, run the tick. The first tick is ``k0``.

        Returns True when a command port asked for ``reset_faults`` in FAULT (the caller re-enables
        and calls again). With a port a fault does not end the loop: the ticks go on in FAULT
        (zero current, quick stop, every tick logged) until ``reset_faults``, a signal or ``shutdown``.
        """
        cfg, rep = self.cfg, self.report
        h = cfg.h
        period_ns = int(round(h * 1e9))
        end_tick = None if self.duration is None else int(round(self.duration / h))
        log_health = logger.health   # disk full / writer dead: see stoftsmc_daemon.log
        tick = ControlTick(master, ctrl, ref, safety, logger.record, logger.commit, h=h,
                           budget_ns=int(self.collect_fraction * period_ns),
                           copy_state=StateCopier(logger, ctrl), extrapolate_s=cfg.safety.extrapolate_stale_s)
        logged = len(safety.history)
        tk = Ticker(period_ns)
        self.ticker = tk
        view = self.view
        if view is not None:
            view.ticker = tk
        # Request sources, polled in this order at the start of each RUN tick; each returns None
        # (allocating nothing) or the reason for a controlled stop.
        def signalled(k: int, now: int) -> str | None:
            sig = self._signal
            return None if sig is None else f"{signal.Signals(sig).name} received: controlled stop"

        def duration_reached(k: int, now: int) -> str | None:
            return None if end_tick is None or k < end_tick else f"duration {self.duration:g} s reached: controlled stop"

        def log_trouble(k: int, now: int) -> str | None:
            status = log_health(now)
            return logger.health_reason(status) if status in STOP_STATUSES else None

        sources = [signalled, duration_reached, log_trouble]
        if view is not None:
            sources.append(lambda k, now: view.stop_request)      # the command port's shutdown
        tk.start()
        tk.k = k0                  # tick numbers go on across a reset_faults (one log, one time base)
        again = False
        while True:
            tk.wait()
            k = tk.k
            if safety.state == State.RUN:
                for source in sources:
                    why = source(k, tk.wake_ns)
                    if why is not None:
                        safety.request_stop(why, k)
                        break
            if view is not None:
                view.begin = k          # the port's snapshot is a copy taken while begin == end
            st = tick.run(k, tk)
            if view is not None:
                view.end = k
            if len(safety.history) != logged:
                logged = self._log_transitions(safety, logger, logged, tick.sync_no)
            notifier.watchdog(tick.t_out_ns)
            if st == State.STOPPED or (st == State.FAULT and self.port is None):
                break
            if st == State.FAULT:           # with a port: stay up in FAULT until told
                if view.reset_request is not None:
                    again = True
                    break
                if self._signal is not None or view.stop_request is not None:
                    break
            tk.finish()
        rep.ticks += tk.ticks + 1
        rep.last_tick = tk.k
        rep.overruns += tk.overruns
        rep.missed += tk.missed
        return again

    def _recover(self, master, model, ctrl, logger, k0: int) -> Safety:
        """[non-RT] reset_faults from FAULT: fault reset and enable commanding gravity torque, the brakes
        open under it, the pose measured, a new safety machine, the law reset, hold the pose from tick k0."""
        view = self.view
        who, view.reset_request = view.reset_request, None
        master.enable(reset_faults=True, hold=model.gravity(master.feedback.q))
        release = max(self.cfg.bus.brake.ticks(self.cfg.h)[1])
        q0 = self._measured_pose(master, model, release + SETTLE_ROUNDS, paced=True)
        safety = self.safety = view.safety = self._safety(model)
        ctrl.reset(q0)
        self.port.hold_at(q0, k0)
        logger.event("info", "state", f"RUN: {who}: drives enabled, brakes open, measured pose {_fmt(q0)} rad, "
                     "holding", tick=k0, data={"state": "RUN", "sync": master.feedback.tick})
        return safety

    def _log_transitions(self, safety: Safety, logger, logged: int, sync: int) -> int:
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

    # ------------------------------------------------------------------ shut-down [non-RT]
    def _shut_down(self, master, faulted: bool) -> None:
        if master is None:
            return
        try:
            if faulted or (hasattr(self, "safety") and self.safety.state == State.FAULT):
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
        finally:
            master.close()


def _warm(ctrl, ref, q0, h: float) -> None:
    """[non-RT] Run the law and the reference a few times at rest so the first ticks pay no first-call costs."""
    n = len(q0)
    qr, vr, ar = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(5):
        ref.sample(i * h, qr, vr, ar)
        ctrl.step(q0, np.zeros(n), qr, vr, ar)


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(a):.4f}" for a in x) + "]"

