"""Know before moving: the daemon times the drives' exchange over paced rounds before enable and the
brakes-release rounds, and refuses the motion when their p99 is above the feedback deadline
(in-process, FakeMaster).

The slow exchange is scripted (the fake master answers 3 ms late on every timed round, five
times the 0.6 ms deadline of h = 1 ms), so a slower machine only makes it slower: the refusal
does not depend on this host's speed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from stoftsmc_base.errors import RuntimeFault
from stoftsmc_daemon.cli import main
from stoftsmc_daemon.config import load_config, packaged_config
from stoftsmc_daemon.daemon import Daemon
from stoftsmc_daemon.startup import CHECK_ROUNDS_BEFORE_ENABLE, SETTLE_ROUNDS
from tests.fake_master import FakeMaster

CFG = load_config(packaged_config("demo.yaml"))
Q0 = np.array(CFG.robot.initial_position, dtype=float)
RELEASE = max(CFG.bus.brake.ticks(CFG.h)[1])
# sync indices: SETTLE_ROUNDS + CHECK_ROUNDS_BEFORE_ENABLE rounds before enable, then SETTLE_ROUNDS +
# RELEASE after it; the first SETTLE_ROUNDS of each are not timed
BEFORE = CHECK_ROUNDS_BEFORE_ENABLE
ENABLED_AT = SETTLE_ROUNDS + BEFORE
SLOW = {i: [("slow", 0.003)] for i in range(SETTLE_ROUNDS, ENABLED_AT + SETTLE_ROUNDS + RELEASE)}


def _daemon(tmp_path, script, cfg=CFG):
    made = []

    def factory(bus_cfg, h):
        m = FakeMaster(bus_cfg, h, q0=Q0, script=script)
        made.append(m)
        return m

    return Daemon(cfg, case="I", duration=0.3, log_dir=tmp_path, rt_priority=0, lock_memory=False,
                  master_factory=factory), made


def test_a_slow_exchange_refuses_the_motion_with_the_figures_and_holds_the_arm_while_it_brakes(tmp_path):
    d, made = _daemon(tmp_path, SLOW)
    with pytest.raises(RuntimeFault) as err:
        d.run()
    msg = str(err.value)
    assert "\n" not in msg
    m = re.fullmatch(r"motion not started: the drives' exchange took (\d+) / (\d+) / (\d+) us \(median / p99 / max "
                     r"of (\d+) rounds: (\d+) before enable, (\d+) brakes-release\), p99 above the feedback "
                     r"deadline 600 us \(--feedback-deadline "
                     r"0\.6 of h = 1 ms\); arm held and braked", msg)
    assert m, msg
    med, p99, top, rounds, before, release = (int(x) for x in m.groups())
    assert 3000 <= med <= p99 <= top and (rounds, before, release) == (BEFORE + RELEASE, BEFORE, RELEASE)
    assert d.report.exit_code == 1 and d.report.state == "FAULT"
    fm = made[0]
    # never cyclic (no loop tick), brakes engaged under torque, then zero current, disabled, closed
    assert fm.calls == ["open", "configure", "enable", "engage_brakes", "disable", "close"]
    assert len(fm.quick_stops) == 1
    brake_rounds = max(CFG.bus.brake.ticks(CFG.h)[0]) + SETTLE_ROUNDS
    held = fm.written[-brake_rounds:]                  # what the drives got while their brakes closed
    assert all(np.abs(t).max() > 0 for t in held)      # the gravity torque, not zero
    assert d.report.files and all(Path(f).stat().st_size > 0 for f in d.report.files)   # the log closed


def test_the_cli_prints_the_refusal_as_one_line_and_exits_1(tmp_path, monkeypatch, capsys):
    import stoftsmc_daemon.daemon as daemon_mod

    real = daemon_mod.Daemon

    def slow_daemon(*a, **kw):
        kw["master_factory"] = lambda bus_cfg, h: FakeMaster(bus_cfg, h, q0=Q0, script=SLOW)
        return real(*a, **kw)

    monkeypatch.setattr(daemon_mod, "Daemon", slow_daemon)
    rc = main(["run", "--config", str(packaged_config("demo.yaml")), "--case", "I", "--duration", "0.3",
               "--log-dir", str(tmp_path), "--rt-priority", "0", "--no-mlock"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert [ln for ln in err if "motion not started" in ln] == [err[-1]]
    assert err[-1].startswith("stoftsmc run: motion not started: the drives' exchange took ")


def test_a_healthy_exchange_starts_the_motion(tmp_path):
    d, made = _daemon(tmp_path, None)
    try:
        refused = None
        d.run()
    except RuntimeFault as exc:
        refused = str(exc)
    assert len(d.exchange_ns) == RELEASE + SETTLE_ROUNDS and len(d.exchange_before_ns) == BEFORE
    _decision_follows_the_measurement(d, made, refused)


def _timed(d) -> np.ndarray:
    return np.concatenate([d.exchange_before_ns, d.exchange_ns[SETTLE_ROUNDS:]])


def _decision_follows_the_measurement(d, made, refused) -> None:
    # The fake exchange costs microseconds; only the host's preemption can push its p99 past the
    # 600 us deadline. The decision must follow the measurement either way.
    if np.percentile(_timed(d), 99) > 0.6 * CFG.h * 1e9:
        assert refused is not None and refused.startswith("motion not started") and "cyclic True" not in made[0].calls
    else:
        assert refused is None and d.report.exit_code == 0 and "cyclic True" in made[0].calls


def test_one_slow_round_does_not_set_the_p99(tmp_path):
    """One 3 ms round among the ~300 timed ones: the p99 lies between the 297th and 298th of them
    sorted, so the slow round (the largest) does not set it. Of the 60 brakes-release rounds alone
    (the check before the rounds before enable) the p99 was 0.41 x the largest + 0.59 x the
    next: >= 1230 us, a refusal."""
    d, made = _daemon(tmp_path, {ENABLED_AT + SETTLE_ROUNDS + RELEASE // 2: [("slow", 0.003)]})
    try:
        refused = None
        d.run()
    except RuntimeFault as exc:
        refused = str(exc)
    timed = _timed(d)
    assert len(timed) == BEFORE + RELEASE and timed.max() >= 3e6
    assert np.percentile(timed, 99) <= np.sort(timed)[-2]        # not the slow round's
    _decision_follows_the_measurement(d, made, refused)


def test_with_the_check_off_a_slow_exchange_still_starts(tmp_path):
    import dataclasses

    cfg = dataclasses.replace(CFG, safety=CFG.safety.model_copy(update={"start_exchange_check": False}))
    # no rounds timed before enable: the release rounds come right after the first SETTLE_ROUNDS
    slow = {i: [("slow", 0.003)] for i in range(SETTLE_ROUNDS, 2 * SETTLE_ROUNDS + RELEASE)}
    d, made = _daemon(tmp_path, slow, cfg)
    assert d.run().exit_code == 0 and "cyclic True" in made[0].calls
    assert np.percentile(d.exchange_ns[SETTLE_ROUNDS:], 99) > 0.6 * CFG.h * 1e9   # it was slow
    assert len(d.exchange_before_ns) == 0                  # and no rounds were timed before enable
