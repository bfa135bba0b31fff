"""set_gains' switch in the tick, in process against the fake master: at a tick boundary, bumpless, nothing allocated.

PD + gravity (``tau_cmd = Kp·e1 + Kd·e2 + g(q)``, checked by hand from the record) on demo.yaml's
arm tracking Case I; gain set ``stiff`` is ``tuned`` with Kp and Kd tripled; the torque-rate limit
is 2000 N·m/s, i.e. 2 N·m per 1 ms tick: the switch asks for 12, 6.7 and 6.5 N·m more on joints
1-3 (cut to 2 by the output stage) and 1.3, 0.9, 0.6 on joints 4-6 (passed as asked).
"""

from __future__ import annotations

import copy
import tracemalloc

import numpy as np
import pytest

from stoftsmc_daemon.config import load_config_data, packaged_config, parse_config
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.gain_switch import GainSwitch
from stoftsmc_daemon.log.schema import FLAG_RATE_LIMITED_SHIFT
from stoftsmc_daemon.model import RobotModel
from stoftsmc_daemon.port.handover import GainHandOver
from stoftsmc_daemon.safety import State
from tests.helpers.tick_rig import H, Rig

RATE = 2000.0         # N·m/s: 2 N·m per tick; Case I's own steps up to here are at most 0.34 N·m
SWITCH_AT = 20        # tick: Case I has started (the fake arm stands still: e1 is the reference's way)


def _cfg(law="pd-gravity"):
    d = load_config_data(packaged_config("demo.yaml"))
    d["controller"]["law"] = law
    d["robot"]["torque_rate_limit"] = RATE
    stiff = copy.deepcopy(d["gains"]["tuned"])
    stiff["pd"] = {k: [3.0 * x for x in v] for k, v in stiff["pd"].items()}
    stiff["ftsmc"]["alpha"] = 0.6
    d["gains"]["stiff"] = stiff
    return parse_config(d, "demo.yaml + stiff")


CFG = _cfg()


@pytest.fixture(scope="module")
def model():
    return RobotModel(CFG.robot.urdf)


def test_switch_takes_effect_at_the_tick_boundary_within_the_rate_limit(model):
    rig = Rig(model, cfg=CFG)
    slot = GainHandOver()
    rig.tick.gains = slot
    for k in range(SWITCH_AT):
        assert rig.run(k) == State.RUN
    sw = GainSwitch(rig.ctrl.law, CFG.gains("tuned"), CFG.gains("stiff"))
    assert sw.changes == ["g"] and (sw.previous, sw.name) == ("tuned", "stiff")
    number = slot.post(sw)
    assert slot.taken == 0 and rig.ctrl.law.g[K.KP, 0] == 2000.0      # nothing applied between ticks
    for k in range(SWITCH_AT, SWITCH_AT + 20):
        assert rig.run(k) == State.RUN
    assert (slot.taken, slot.taken_tick, slot.refused) == (number, SWITCH_AT, 0)
    log = rig.log
    tuned, stiff = CFG.gains("tuned").pd, CFG.gains("stiff").pd
    grav = np.array([model.gravity(q) for q in log["q"]])
    for name, rows, g in (("tuned", slice(0, SWITCH_AT), tuned), ("stiff", slice(SWITCH_AT, None), stiff)):
        expect = np.asarray(g.Kp) * log["e1"][rows] + np.asarray(g.Kd) * log["e2"][rows] + grav[rows]
        assert np.allclose(log["tau_cmd"][rows], expect, rtol=0, atol=1e-9), name
    # The step at the switch: what stiff asks for jumps by ΔKp·e1 + ΔKd·e2 (hand-derived here);
    # the output stage moves tau by at most RATE·h = 2 N·m, exactly that where it asks more.
    k = SWITCH_AT
    prev, now, cmd = log["tau"][k - 1], log["tau"][k], log["tau_cmd"][k]
    jump = (np.asarray(stiff.Kp) - tuned.Kp) * log["e1"][k] + (np.asarray(stiff.Kd) - tuned.Kd) * log["e2"][k]
    assert np.allclose(cmd - (np.asarray(tuned.Kp) * log["e1"][k] + np.asarray(tuned.Kd) * log["e2"][k] + grav[k]),
                       jump, rtol=0, atol=1e-9)
    cut = np.abs(cmd - prev) > RATE * H
    print(f"switch at tick {k}: stiff asks for a step of {np.round(cmd - prev, 4)} N·m, applied "
          f"{np.round(now - prev, 4)} N·m (limit {RATE * H:g} per tick)")
    assert cut.tolist() == [True, True, True, False, False, False]
    assert np.all(np.abs(now - prev) <= RATE * H * (1 + 1e-12))
    assert np.array_equal(now[cut], (prev + np.sign(cmd - prev) * RATE * H)[cut])
    assert np.array_equal(now[~cut], cmd[~cut])
    bits = int(log["flags"][k]) >> FLAG_RATE_LIMITED_SHIFT    # the record's rate-limit bits (bit j: joint j)
    assert [bool(bits >> j & 1) for j in range(6)] == cut.tolist()
    steps = np.abs(np.diff(log["tau"], axis=0))
    assert steps.max() <= RATE * H * (1 + 1e-12)       # and on no other tick either


def test_a_switch_posted_outside_run_is_refused_and_the_gains_stay(model):
    rig = Rig(model, cfg=CFG)
    slot = GainHandOver()
    rig.tick.gains = slot
    for k in range(5):
        rig.run(k)
    rig.safety.request_stop("test: stop", 5)
    number = slot.post(GainSwitch(rig.ctrl.law, CFG.gains("tuned"), CFG.gains("stiff")))
    rig.run(5)
    assert (slot.taken, slot.refused) == (0, number)
    assert rig.ctrl.law.g[K.KP].tolist() == list(CFG.gains("tuned").pd.Kp)


def test_sto_ftsmc_switch_sets_its_rows_and_alpha_and_keeps_the_observer(model):
    cfg = _cfg("sto-ftsmc")
    rig = Rig(model, cfg=cfg)
    for k in range(50):
        rig.run(k)
    law = rig.ctrl.law
    z = rig.ctrl.buf[[K.ZS2, K.ZS3]].copy()
    g_before = law.g.copy()
    sw = GainSwitch(law, cfg.gains("tuned"), cfg.gains("stiff"))
    assert sw.changes == ["alpha"]            # stiff differs from tuned there only (pd is not this law's)
    sw.apply()
    assert law.alpha == 0.6 and np.array_equal(law.g, g_before)
    assert np.array_equal(rig.ctrl.buf[[K.ZS2, K.ZS3]], z)    # the observer's state carried over


def test_applying_a_prepared_switch_allocates_nothing(model):
    rig = Rig(model, cfg=CFG, keep=False)
    slot = GainHandOver()
    rig.tick.gains = slot
    law = rig.ctrl.law
    there = GainSwitch(law, CFG.gains("tuned"), CFG.gains("stiff"))
    back = GainSwitch(law, CFG.gains("stiff"), CFG.gains("tuned"))
    for k in range(100):
        rig.run(k)
    tracemalloc.start(5)
    try:
        for i in range(20):
            slot.item = (1000 + i, there if i % 2 == 0 else back)    # the port's one store, before the tick
            before = tracemalloc.take_snapshot()
            rig.run(100 + i)
            after = tracemalloc.take_snapshot()
            mine = [s for s in after.compare_to(before, "traceback") if s.count_diff > 0
                    and any(f.filename.endswith(("control/gain_switch.py", "port/handover.py")) for f in s.traceback)]
            assert not mine, mine[0].traceback.format()
            assert slot.taken == 1000 + i
    finally:
        tracemalloc.stop()
    assert slot.taken_tick == 119 and law.g[K.KP].tolist() == list(CFG.gains("tuned").pd.Kp)
