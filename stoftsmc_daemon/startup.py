"""The daemon's start-up rounds: SYNC/feedback exchanges that measure the pose before the loop runs.

[non-RT] throughout. Used by :class:`~.daemon.Daemon` before enable (power off, brakes closed), while
the brakes open under gravity torque, and after an operator's ``reset_faults``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from stoftsmc_base.errors import DriveError

from .config import Config
from .safety import Safety

FIRST_FEEDBACK_S = 0.5       # s, wait for each start-up feedback sample (measured pose)
SETTLE_ROUNDS = 3            # start-up SYNC rounds before the loop (see measured_pose)
# Paced rounds with power off and the brakes closed, timed for the start-up exchange check beside the
# brakes-release rounds: ~300 exchanges in all at 1 ms, so their p99 is not merely the largest of 60.
CHECK_ROUNDS_BEFORE_ENABLE = 240


def round_wait_s(cfg: Config) -> float:
    """s, how long a start-up round waits for every drive's answer: the master's heartbeat goes out
    with each SYNC, so never past a third of the drives' consumer time."""
    return min(max(FIRST_FEEDBACK_S, 10 * cfg.h), cfg.bus.heartbeat_consumer_ms / 3000.0)


def measured_pose(master, model, cfg: Config, rounds: int, paced: bool = False, enabled: bool = False,
                  stopped: Callable[[], bool] = lambda: False) -> tuple[np.ndarray, np.ndarray]:
    """``rounds`` SYNC/feedback rounds, each commanding g(q) of the pose just measured; returns the pose
    (rad) and each round's exchange, SYNC sent to every drive's feedback in (ns; zeros after a stop).

    Before enable the torque is not applied (the brakes hold); after enable (``enabled``) it holds
    the arm while the brakes open. ``paced``: one round per h, as the loop's (the brakes' time is
    wall-clock on a real drive, and the exchange check times rounds at the loop's pace). Several
    rounds rather than one: the first exchanges pay first-call costs on the far side (a simulated
    drive's plant); the loop should not. A drive without feedback, lost, faulted or (after enable)
    not enabled, or a non-finite pose, stops the start with a DriveError naming it. ``stopped()``
    true (a signal) ends the rounds early.
    """
    fb = master.feedback
    wait_ns = int(round_wait_s(cfg) * 1e9)
    exchange = np.zeros(rounds, dtype=np.int64)
    # A lost answer is what a real bus does now and then: as in the loop, a drive stops the
    # start only after safety.feedback_missing_ticks rounds in a row without feedback.
    missing_limit = cfg.safety.feedback_missing_ticks
    misses = np.zeros(len(fb.q), dtype=np.int64)
    for r in range(rounds):
        t0 = time.monotonic()
        t_sync = time.monotonic_ns()
        master.sync()
        master.collect(t_sync + wait_ns)
        exchange[r] = time.monotonic_ns() - t_sync
        if stopped():
            break       # the loop's first tick stops (brakes still closing: it holds first)
        misses = np.where(fb.missing, misses + 1, 0)
        for j in range(len(fb.q)):
            what = ("no feedback" if misses[j] >= missing_limit else "lost" if not fb.alive[j] else
                    "reports a fault" if enabled and fb.fault[j] else
                    "left its enabled state" if enabled and not fb.enabled[j] else "")
            if what:
                raise DriveError(f"joint {j + 1} {what} during start-up: {fb.describe_state(j)}")
        if not np.all(np.isfinite(fb.q)):
            raise DriveError(f"non-finite start pose {fmt(fb.q)} rad")
        master.write(model.gravity(fb.q))       # a joint missing this round: its last sample
        if paced:
            time.sleep(max(0.0, cfg.h - (time.monotonic() - t0)))
    return fb.q.copy(), exchange


def safety_for(cfg: Config, model) -> Safety:
    """A new safety state machine for ``cfg``'s limits (the model's where the config names none)."""
    r, s, h = cfg.robot, cfg.safety, cfg.h
    # BRAKE phase: until every drive has left torque-on (its brake holds); at most twice the
    # slowest brake's engage time plus 10 ticks (a SYNC lost on the way, the statusword's delay)
    brake_ticks = 2 * max(cfg.bus.brake.ticks(h)[0]) + 10
    return Safety(r.soft_lower if r.soft_lower is not None else model.lower,
                  r.soft_upper if r.soft_upper is not None else model.upper,
                  r.velocity_limit if r.velocity_limit is not None else model.velocity_limit,
                  missing_ticks=s.feedback_missing_ticks, overrun_ticks=s.overrun_ticks,
                  ramp_ticks=round(s.stop_ramp_s / h), hold_tolerance=s.stop_hold_tolerance,
                  hold_max_ticks=round(s.stop_hold_max_s / h), brake_ticks=brake_ticks)


def warm(ctrl, ref, q0, h: float) -> None:
    """Run the law and the reference a few times at rest so the first ticks pay no first-call costs."""
    n = len(q0)
    qr, vr, ar = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(5):
        ref.sample(i * h, qr, vr, ar)
        ctrl.step(q0, np.zeros(n), qr, vr, ar)


def fmt(x) -> str:
    """A pose for a log line: ``[0.1234, …]``."""
    return "[" + ", ".join(f"{float(a):.4f}" for a in x) + "]"
