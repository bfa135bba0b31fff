"""The daemon's tick loop [RT]: wake at each deadline, poll the request sources, run the tick.

A request source is a callable ``(k, now_ns) -> str | None``: None (allocating nothing) or the
reason for a controlled stop. :func:`request_sources` lists the daemon's: a signal, the end of
``duration``, the log's health, and the command port's shutdown when there is a port. They are
polled in that order at the start of each RUN tick; the first reason given stops the run.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any, Protocol

from .config import Config
from .controller_state import StateCopier
from .log.logger import STOP_STATUSES
from .loop import Ticker
from .safety import Safety, State
from .sdnotify import Notifier
from .tick import ControlTick

RequestSource = Callable[[int, int], "str | None"]


class LoopOwner(Protocol):
    """What the loop reads of the run that owns it (:class:`~.daemon.Daemon`) and sets on it."""

    cfg: Config
    duration: float | None
    collect_fraction: float
    signal_received: int | None      # set by the signal handler
    view: Any                        # the command port's and live view's LoopView, or None
    port: Any                        # the command port, or None
    report: Any                      # the RunReport the loop's counters go into
    tick: Any
    ticker: Any

    def log_transitions(self, safety: Safety, logger: Any, logged: int, sync: int) -> int: ...


def request_sources(daemon: LoopOwner, logger) -> list[RequestSource]:
    """The daemon's request sources, in polling order."""
    end_tick = None if daemon.duration is None else round(daemon.duration / daemon.cfg.h)
    log_health = logger.health   # disk full / writer dead: see stoftsmc_daemon.log

    def signalled(k: int, now: int) -> str | None:
        sig = daemon.signal_received
        return None if sig is None else f"{signal.Signals(sig).name} received: controlled stop"

    def duration_reached(k: int, now: int) -> str | None:
        return None if end_tick is None or k < end_tick else f"duration {daemon.duration:g} s reached: controlled stop"

    def log_trouble(k: int, now: int) -> str | None:
        status = log_health(now)
        return logger.health_reason(status) if status in STOP_STATUSES else None

    sources: list[RequestSource] = [signalled, duration_reached, log_trouble]
    view = daemon.view
    if view is not None:
        sources.append(lambda k, now: view.stop_request)      # the command port's shutdown
    return sources


def run_loop(daemon: LoopOwner, master, ctrl, ref, safety: Safety, logger, notifier: Notifier, k0: int = 0) -> bool:
    """[RT] Run ticks from ``k0`` until a stop, or a fault without a command port.

    Returns True when a command port asked for ``reset_faults`` in FAULT (the caller re-enables
    and calls again). With a port a fault does not end the loop: the ticks go on in FAULT
    (zero current, quick stop, every tick logged) until ``reset_faults``, a signal or ``shutdown``.
    """
    cfg, rep = daemon.cfg, daemon.report
    h = cfg.h
    period_ns = round(h * 1e9)
    tick = ControlTick(master, ctrl, ref, safety, logger.record, logger.commit, h=h,
                       budget_ns=int(daemon.collect_fraction * period_ns),
                       copy_state=StateCopier(logger, ctrl), extrapolate_s=cfg.safety.extrapolate_stale_s,
                       gains=None if daemon.port is None else daemon.port.gains)
    daemon.tick = tick
    logged = len(safety.history)
    tk = Ticker(period_ns)
    daemon.ticker = tk
    view = daemon.view
    if view is not None:
        view.ticker = tk
    sources = request_sources(daemon, logger)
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
            logged = daemon.log_transitions(safety, logger, logged, tick.sync_no)
        notifier.watchdog(tick.t_out_ns)
        if st == State.STOPPED or (st == State.FAULT and daemon.port is None):
            break
        if st == State.FAULT:           # with a port: stay up in FAULT until told
            if view.reset_request is not None:
                again = True
                break
            if daemon.signal_received is not None or view.stop_request is not None:
                break
        tk.finish()
    rep.ticks += tk.ticks + 1
    rep.last_tick = tk.k
    rep.overruns += tk.overruns
    rep.missed += tk.missed
    return again
