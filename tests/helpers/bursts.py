"""Scripted bursts of stale and skipped ticks for every registered law, in-process: ControlTick on a
PlantMaster (tests/fake_master.py) with demo.yaml's simulated arm, Case I.

One run is ``TICKS`` loop ticks; a scenario's burst starts at tick ``BURST_AT`` (the arm in motion).
``stale n``: n consecutive ticks whose feedback misses on every joint; ``skip m``: the tick
before overruns and the loop skips m ticks (the drives hold their torque through them);
``mixed``: stale 3, skip 3, stale 8 back to back; ``repeated``: for 200 ticks one stale tick
in four and one skipped in seven (the faulted demo log's pattern). The figures compare a
scenario with the nominal run of the same law (:func:`burst_figures`); tests/test_bursts.py
asserts them, bench/burst_table.py prints them. Not a test module (pytest does not collect it).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from stoftsmc_daemon.config import load_config, load_config_data, merge, packaged_config, parse_config
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.log.schema import RECORD_DTYPE, SATURATION_MASK
from stoftsmc_daemon.plant import Plant
from stoftsmc_daemon.reference.kinds import make_reference
from stoftsmc_daemon.safety import Safety, State
from stoftsmc_daemon.tick import ControlTick
from tests.fake_master import PlantMaster

CFG = load_config(packaged_config("demo.yaml"))      # the realistic profile: the joints bend
# The rigid laws are for rigid joints: on the gears' springs they chatter at the torque limits even
# without a burst (docs/elastic-joints.md), so they are measured on demo.yaml with the springs off.
RIGID_CFG = parse_config(merge(load_config_data(packaged_config("demo.yaml")), {"plant": {"elastic_joints": False}}),
                         str(packaged_config("demo.yaml")))
# A law for motor-encoder-only drives (sto-ftsmc-ej-motor): the bending joints seen from the motor side.
MOTOR_CFG = parse_config(merge(load_config_data(packaged_config("demo.yaml")),
                               {"bus": {"cia402": {"feedback": "motor"}}}), str(packaged_config("demo.yaml")))


def config_for(law: str):
    """demo.yaml as the law is meant for: bending joints for a law that needs the dual-encoder feedback
    (link position and motor velocity, ``Law.feedback``) or the motor encoder alone, rigid joints for
    the others."""
    from stoftsmc_daemon.control.laws import law_class

    feedback = tuple(law_class(law).feedback)
    return CFG if feedback == ("dual",) else MOTOR_CFG if feedback == ("motor",) else RIGID_CFG
BURST_AT = 1200          # tick: 1.2 s into Case I
TICKS = 2000
RECOVER = 50             # ticks after a burst's end by which the error is back in band
BAND = 2.0               # × the nominal run's band
WINDOW = 512             # ticks of torque change whose spectrum is compared (from RECOVER after the burst)
F_MIN = 10.0             # Hz: oscillation is what is above this
RATE_SHIFT = 24          # log.schema.FLAG_RATE_LIMITED_SHIFT (absent before the rate limit)


def _scenario(name: str) -> tuple[set[int], set[int]]:
    """(stale ticks, skipped ticks)."""
    b = BURST_AT
    kind, _, n = name.partition(" ")
    if kind == "stale":
        return set(range(b, b + int(n))), set()
    if kind == "skip":
        return set(), set(range(b + 1, b + 1 + int(n)))
    if kind == "mixed":
        return set(range(b, b + 3)) | set(range(b + 7, b + 15)), set(range(b + 4, b + 7))
    if kind == "repeated":
        stale = {k for k in range(b, b + 200) if k % 4 == 0}
        return stale, {k for k in range(b, b + 200) if k % 7 == 3 and k - 1 not in stale}
    if kind == "nominal":
        return set(), set()
    raise ValueError(name)


SCENARIOS = ("stale 1", "stale 3", "stale 8", "stale 15", "skip 1", "skip 3", "skip 8", "mixed", "repeated")


def gain_set_for(law: str) -> str:
    """The config's gain set: the law's own (``Config.own_gain_set``: demo.yaml's ``tuned-sto-lsmc``), else
    the controller's if it has every key the law reads, else the first that has."""
    from stoftsmc_daemon.control.laws import law_class

    cls = law_class(law)
    cfg = config_for(law)
    own = cfg.own_gain_set(law)
    names = [*([own] if own else []), cfg.controller.gains, *cfg.gain_sets]
    for name in names:
        if not cfg.gain_sets[name].missing_for(cls):
            return name
    raise LookupError(f"no gain set in demo.yaml has the keys of law {law}")


@dataclass
class Run:
    law: str
    scenario: str
    burst_end: int        # first tick after the last stale or skipped one
    state: str
    e1: np.ndarray        # (TICKS, n) rad, per tick (a skipped tick repeats the last record)
    tau: np.ndarray       # (TICKS, n) N·m applied (a skipped tick: the torque the drives held)
    sat: np.ndarray       # (TICKS, n) bool, joint clipped to its torque limit
    rate: np.ndarray      # (TICKS, n) bool, joint rate limited
    last: int             # the last tick run
    records: np.ndarray | None = None   # every cycle record, if asked for (RECORD_DTYPE)


def run(model, law: str, scenario: str = "nominal", keep: bool = False, hold: bool = True) -> Run:
    """``law`` through ``scenario``; ``hold=False`` turns off the output stage's torque hold on
    joints blind past dead reckoning's horizon (to show what it prevents)."""
    stale, skipped = _scenario(scenario)
    cfg = config_for(law)
    h = cfg.h
    ctrl = Controller.from_config(cfg, model, law=law, gains=gain_set_for(law))
    if not hold:
        ctrl.buf[K.HOLD_AFTER] = np.inf
    q0 = np.array(cfg.robot.initial_position, dtype=float)
    master = PlantMaster(cfg.bus, h, Plant.from_config(cfg, "I"), q0, stale=stale, hold=model.gravity(q0))
    ref = make_reference(cfg.cases["I"].reference, q0, model=model, h=h, duration=TICKS * h)
    s = cfg.safety
    safety = Safety(model.lower, model.upper, model.velocity_limit, missing_ticks=s.feedback_missing_ticks,
                    overrun_ticks=s.overrun_ticks, ramp_ticks=0)
    rec = np.zeros(1, RECORD_DTYPE)
    kept: list[np.ndarray] = []
    tick = ControlTick(master, ctrl, ref, safety, rec, (lambda: kept.append(rec.copy())) if keep else (lambda: None),
                       h=h, budget_ns=10**9)
    ctrl.reset(master.q.copy())
    timing = SimpleNamespace(wake_ns=0, late_ns=0, last_overrun=False, consecutive_overruns=0)
    n = ctrl.n
    e1, tau = np.zeros((TICKS, n)), np.zeros((TICKS, n))
    sat, rate = np.zeros((TICKS, n), bool), np.zeros((TICKS, n), bool)
    bit = 1 << np.arange(n)
    state = State.RUN
    last = 0
    for k in range(TICKS):
        if k in skipped:
            e1[k], tau[k] = e1[k - 1], tau[k - 1]     # the drives hold the last setpoint
            continue
        timing.last_overrun = k - 1 in skipped
        timing.consecutive_overruns = int(timing.last_overrun)
        master.at_tick(k)
        state = tick.run(k, timing)
        e1[k], tau[k] = rec["e1"][0], rec["tau"][0]
        flags = int(rec["flags"][0])
        sat[k] = (flags & SATURATION_MASK & bit) != 0
        rate[k] = ((flags >> RATE_SHIFT) & bit) != 0
        last = k
        if state != State.RUN:
            break
    e1[last + 1:], tau[last + 1:] = np.nan, np.nan
    end = max(stale | skipped, default=BURST_AT - 1) + 1
    return Run(law, scenario, end, state.name, e1, tau, sat, rate, last, np.concatenate(kept) if keep else None)


def peak_above(tau: np.ndarray, h: float, f_min: float = F_MIN) -> np.ndarray:
    """Per joint: the largest magnitude of the spectrum of Δτ (N·m per tick) above ``f_min`` Hz."""
    d = np.diff(tau, axis=0)
    d = d - d.mean(axis=0)
    spec = np.abs(np.fft.rfft(d * np.hanning(len(d))[:, None], axis=0))
    f = np.fft.rfftfreq(len(d), h)
    return spec[f > f_min].max(axis=0)


def burst_figures(nominal: Run, burst: Run, h: float) -> dict:
    """Per joint, from the burst on (ticks ≥ BURST_AT) against the nominal run over the same ticks:

    ``peak_err`` (rad) and ``band`` = the nominal max |e1| over them; ``worst_after`` = max |e1|
    from ``burst_end + RECOVER`` on, over ``band``; ``extra_sat`` = saturated ticks beyond the
    nominal run's; ``rate`` = rate-limited ticks; ``spectrum`` = peak of Δτ's spectrum above
    F_MIN over WINDOW ticks from ``burst_end + RECOVER`` on (after the recovery the error bound
    allows: what still rings then is an oscillation, a decayed step response is not), over the
    nominal's over the same ticks.
    """
    b, end = BURST_AT, burst.burst_end
    band = np.abs(nominal.e1[b:]).max(axis=0)
    after = end + RECOVER
    w = slice(after, after + WINDOW)
    return {
        "state": burst.state,
        "peak_err": np.abs(burst.e1[b:]).max(axis=0),
        "band": band,
        "worst_after": np.abs(burst.e1[after:]).max(axis=0) / band,
        "extra_sat": burst.sat[b:].sum(axis=0) - nominal.sat[b:].sum(axis=0),
        "rate": burst.rate[b:].sum(axis=0),
        "spectrum": peak_above(burst.tau[w], h) / peak_above(nominal.tau[w], h),
    }
