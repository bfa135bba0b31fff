"""Know before moving: the start-up exchange check (``safety.start_exchange_check``).

Over paced rounds before enable (power off, brakes closed) and the brakes-release rounds, the
daemon times each exchange, SYNC sent to every drive's feedback in (:func:`.startup.measured_pose`).
A loop started on an exchange whose p99 is above the feedback deadline would run on stale feedback
tick after tick and fight it; refusing costs a start, a mid-motion overspeed fault costs the
motion. Refused: the drives close their brakes while the pose's gravity torque holds it
(:func:`brake_holding`), then the daemon's fault path zeroes the current, disables, and exits 1
with the one line of :func:`exchange_refusal`.
[non-RT] throughout.
"""

from __future__ import annotations

import time

import numpy as np


def exchange_refusal(before_ns: np.ndarray, release_ns: np.ndarray, collect_fraction: float,
                     h: float) -> str | None:
    """The refusal line if the p99 of the rounds' exchange times (ns per round: ``before_ns`` with
    power off before enable, ``release_ns`` while the brakes open) is above the feedback deadline
    ``collect_fraction · h`` (s), else None (also for no rounds)."""
    exchange_ns = np.concatenate([before_ns, release_ns])
    if len(exchange_ns) == 0:
        return None
    deadline_us = collect_fraction * h * 1e6
    med, p99, top = (float(np.percentile(exchange_ns, p)) / 1000.0 for p in (50, 99, 100))
    if p99 <= deadline_us:
        return None
    return (f"motion not started: the drives' exchange took {med:.0f} / {p99:.0f} / {top:.0f} us "
            f"(median / p99 / max of {len(exchange_ns)} rounds: {len(before_ns)} before enable, "
            f"{len(release_ns)} brakes-release), p99 above the feedback deadline "
            f"{deadline_us:.0f} us (--feedback-deadline {collect_fraction:g} of h = {h * 1e3:g} ms); "
            f"arm held and braked")


def brake_holding(master, model, rounds: int, h: float, wait_s: float) -> None:
    """The drives close their brakes (leaving Operation Enabled the controlled way) while ``rounds``
    rounds, one per ``h``, keep commanding the measured pose's gravity torque."""
    master.engage_brakes()
    fb = master.feedback
    for _ in range(rounds):
        t0 = time.monotonic()
        master.sync()
        master.collect(time.monotonic_ns() + int(wait_s * 1e9))
        master.write(model.gravity(fb.q))
        time.sleep(max(0.0, h - (time.monotonic() - t0)))
