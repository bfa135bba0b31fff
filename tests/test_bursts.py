"""Every registered law rides out bursts of stale and skipped ticks (issue: the main job never faults).

In-process, deterministic: ControlTick on the PlantMaster (tests/fake_master.py: demo.yaml's
simulated arm behind the fake master, the simulated drive's hold-through-a-gap timing), Case I,
the scenarios of tests/helpers/bursts.py. Each law is compared with its own nominal run computed in the
same test, never with a wall clock. The laws are read from the registry when the tests are
collected, so a law added to it later is covered without a line here.

The hand-derived unit tests below pin the arithmetic: the STO over skipped periods (eq. 12 with
no correction, m sub-steps = the closed form), no correction on a stale joint, the DEM's
difference over the elapsed time and the blind time, and the output stage's rate limit. Each law
runs its burst gain set (``bursts.gain_set_for``: its own ``tuned-<law>`` where demo.yaml has one);
a test asserts check-config's delay analysis finds none of them unstable at the plant's delay.
"""

from __future__ import annotations

import numpy as np
import pytest

from stoftsmc_daemon.control import dem_kernels as DK
from stoftsmc_daemon.control import law_kernels as K
from stoftsmc_daemon.control.controller import Controller
from stoftsmc_daemon.control.laws import LAWS
from stoftsmc_daemon.model import RobotModel
from tests.helpers import bursts as B

H = B.CFG.h


@pytest.fixture(scope="module")
def model():
    return RobotModel.of_robot(B.CFG.robot)


def _unstable_at_the_plants_delay(law: str) -> str | None:
    """Why ``law`` cannot ride out bursts on this arm, if ``check-config``'s delay analysis already
    finds its linear loop unstable at the simulated plant's actuation delay (else None)."""
    from stoftsmc_daemon.control import delay

    cls, cfg = LAWS[law], B.config_for(law)
    if cls.linear is None:
        return None
    d = cfg.plant.delay_ticks
    inertia = np.diag(RobotModel.of_robot(cfg.robot).mass_matrix(np.asarray(cfg.robot.initial_position)))
    rep = delay.law_report(cfg.gains(B.gain_set_for(law)), cls.linear, cfg.h, cfg.controller.relaxation,
                           inertia, delays=[d])[d]
    if rep["verdict"] != "unstable":
        return None
    return (f"{law}'s linear loop is unstable at the plant's {d}-tick actuation delay (spectral radius "
            f"{rep['max']:.3f}, check-config [6]): its nominal run is already a limit cycle")


UNSTABLE = {law: why for law in LAWS if (why := _unstable_at_the_plants_delay(law))}


_figures: dict[str, dict[str, dict]] = {}


def _burst_figures(model, law: str) -> dict[str, dict]:
    """{scenario: burst_figures} of ``law``, computed once per module (both tests read them)."""
    if law not in _figures:
        nominal = B.run(model, law)
        assert nominal.state == "RUN"
        _figures[law] = {sc: B.burst_figures(nominal, B.run(model, law, sc), H) for sc in B.SCENARIOS}
    return _figures[law]


@pytest.mark.parametrize("law", list(LAWS))
def test_every_law_rides_out_stale_and_skipped_bursts_without_saturation_and_back_in_band(model, law):
    bad = []
    for sc, f in _burst_figures(model, law).items():
        if f["state"] != "RUN":
            bad.append(f"{sc}: ended {f['state']}")
            continue
        if (f["extra_sat"] > 0).any():
            bad.append(f"{sc}: saturated ticks beyond nominal per joint {f['extra_sat'].tolist()}")
        if (f["worst_after"] > B.BAND).any():
            bad.append(f"{sc}: |e1| {B.RECOVER} ticks after the burst up to {f['worst_after'].max():.2f}x "
                       f"the nominal band")
    assert not bad, f"{law}:\n" + "\n".join(bad)


@pytest.mark.parametrize("law", list(LAWS))
def test_every_law_rides_out_stale_and_skipped_bursts_without_oscillation(model, law):
    bad = []
    for sc, f in _burst_figures(model, law).items():
        assert f["state"] == "RUN", f"{law}, {sc}: ended {f['state']}"
        for j in np.flatnonzero(f["spectrum"] > 2.0):
            bad.append(f"{sc}: J{j + 1} torque-change spectrum above {B.F_MIN:g} Hz {f['spectrum'][j]:.2f}x nominal")
    assert not bad, f"{law}:\n" + "\n".join(bad)


def test_no_registered_law_is_unstable_at_the_plants_delay_on_its_burst_gain_set():
    """Every law is in the burst tests above; one whose linear loop check-config finds unstable at the
    plant's delay (dem-ftsmc on `tuned`, sto-lsmc's joint 6 ringing at 0.953) fails here first."""
    assert UNSTABLE == {}


def test_the_default_rate_limit_does_not_bind_on_the_shipped_laws_nominal_run(model):
    assert not B.run(model, B.CFG.controller.law).rate.any()


@pytest.mark.parametrize("law", list(LAWS))
def test_replay_reruns_a_burst_bit_for_bit_with_its_periods_stale_joints_and_rate_limit(model, law):
    from types import SimpleNamespace

    from stoftsmc_daemon.log.schema import RATE_LIMITED_MASK, STALE_JOINT_MASK
    from stoftsmc_daemon.log_rerun import rerun

    r = B.run(model, law, "mixed", keep=True)
    c = {name: r.records[name] for name in r.records.dtype.names}
    assert (np.diff(c["tick"]) > 1).any() and (c["flags"] & STALE_JOINT_MASK).any()
    if law == "dem-ftsmc":       # its difference quotient's torque meets the rate limit: the replay applies it too
        assert (c["flags"] & RATE_LIMITED_MASK).any()
    logged = SimpleNamespace(cycles=c, meta={}, config={}, resumes=[], events=[])
    got = rerun(logged, Controller.from_config(B.config_for(law), model, law=law, gains=B.gain_set_for(law))).out
    for name in ("tau_cmd", "tau", "z2", "z3"):
        assert np.array_equal(got[name].view(np.int64), c[name].view(np.int64)), name


# ---------------------------------------------------------------------- hand-derived arithmetic

def _buf(n=2):
    b, g = np.zeros((K.ROWS, n)), np.zeros((K.GROWS, n))
    b[K.LIMIT], b[K.RATE], b[K.ELAPSED] = 1e9, np.inf, H
    return b, g


def test_sto_over_skipped_periods_is_m_open_loop_steps_of_eq12():
    b, g = _buf()
    g[K.HL1], g[K.HL2], g[K.L3], g[K.L4] = 5.0, 7.0, 0.3, 0.2     # must not act: there is no sample
    b[K.ZS2], b[K.ZS3] = [0.1, -0.2], [1.0, 2.0]
    b[K.X2] = [9.0, 9.0]
    drift = np.array([3.0, -1.0])
    K.sto_coast(b, drift, 1e-3, 4)
    # z2 + 4 h (drift + z3): 0.1 + 0.004 * 4 = 0.116, -0.2 + 0.004 * 1 = -0.196; z3 held
    np.testing.assert_allclose(b[K.ZS2], [0.116, -0.196], rtol=0, atol=1e-15)
    assert b[K.ZS3].tolist() == [1.0, 2.0]
    # the same as four steps of eq. 12 with the correction off (a stale joint's update)
    s, _ = _buf()
    s[K.ZS2], s[K.ZS3], s[K.X2], s[K.STALE] = [0.1, -0.2], [1.0, 2.0], [9.0, 9.0], 1.0
    for _ in range(4):
        K.sto_update(s, g, drift, 1e-3)
    np.testing.assert_allclose(s[K.ZS2], b[K.ZS2], rtol=0, atol=1e-15)
    assert s[K.ZS3].tolist() == [1.0, 2.0]


def test_sto_corrects_on_a_fresh_joint_only():
    b, g = _buf()
    g[K.HL1], g[K.HL2], g[K.L3], g[K.L4] = 0.0, 0.5, 0.0, 0.25
    b[K.X2] = [1.0, 1.0]                       # x̃2 = 1 on both joints
    b[K.STALE] = [0.0, 1.0]
    K.sto_update(b, g, np.zeros(2), 1e-3)
    # joint 0: z3 = 0 + h L2 sign(1) + L4 * 1 = 0.5 + 0.25; joint 1 (stale): nothing
    assert b[K.ZS3].tolist() == [0.75, 0.0]


def test_output_stage_limits_the_rate_over_the_elapsed_time_then_clips():
    b, _ = _buf(4)
    b[K.RATE] = 1000.0                         # N·m/s
    b[K.ELAPSED] = 3e-3                        # 3 periods since the last output: 3 N·m
    b[K.LIMIT] = [100.0, 100.0, 2.0, 100.0]
    b[K.TAUPREV] = [0.0, 0.0, 0.0, 5.0]
    b[K.TAU_CMD] = [10.0, -1.0, 10.0, np.nan]
    bits = K.saturate(b)
    assert b[K.TAU, :3].tolist() == [3.0, -1.0, 2.0] and np.isnan(b[K.TAU, 3])
    assert bits == (1 << K.RATE_SHIFT) | (1 << (K.RATE_SHIFT + 2)) | (1 << 2)
    assert b[K.TAUPREV, :3].tolist() == [3.0, -1.0, 2.0]


def _blind_run(model, law: str) -> tuple[list[np.ndarray], list[int]]:
    """Ticks 0-5 of ``law`` at rest with a reference stepping 1 mrad a tick; ticks 1-4 stale (the
    position held, as past dead reckoning's horizon); a 2.5 ms horizon, h = 1 ms: ticks 3 and 4
    are blind past it. Returns the applied torques and the rate-limit bits."""
    ctrl = Controller.from_config(B.RIGID_CFG, model, law=law, gains=B.gain_set_for(law))
    ctrl.buf[K.HOLD_AFTER] = 0.0025
    ctrl.buf[K.RATE] = np.inf
    q = np.array(B.CFG.robot.initial_position, dtype=float)
    z = np.zeros(6)
    ctrl.reset(q)
    taus, bits = [], []
    for k in range(6):
        stale = np.full(6, 1 <= k <= 4)
        ctrl.step(q, z, q + 1e-3 * k, z, z, stale=stale)
        taus.append(ctrl.out.tau.copy())
        bits.append(ctrl.out.rate_limited)
    return taus, bits


def test_a_law_on_dead_reckoning_holds_its_torque_once_a_joint_is_blind_past_the_horizon(model):
    taus, bits = _blind_run(model, "pd-gravity")
    # blind 1 and 2 periods (1, 2 ms <= 2.5 ms): the law's torque, which follows the reference
    assert not np.array_equal(taus[1], taus[0]) and not np.array_equal(taus[2], taus[1])
    assert bits[:3] == [0, 0, 0]
    # blind 3 and 4 periods (3, 4 ms > 2.5 ms): the torque of tick 2 exactly, flagged on every joint
    assert np.array_equal(taus[3], taus[2]) and np.array_equal(taus[4], taus[2])
    assert bits[3] == bits[4] == 0b111111
    # fresh again: the law's torque at once (no rate limit here)
    assert not np.array_equal(taus[5], taus[2]) and bits[5] == 0


def test_a_law_with_the_sto_runs_on_its_prediction_when_blind_and_is_not_held(model):
    taus, bits = _blind_run(model, "sto-ftsmc")
    assert not np.array_equal(taus[3], taus[2]) and not np.array_equal(taus[4], taus[3])
    assert bits == [0] * 6


def test_controller_carries_the_sto_over_the_skipped_periods_with_the_torque_last_output(model):
    ctrl = Controller.from_config(B.CFG, model, law="sto-ftsmc")
    q = np.array(B.CFG.robot.initial_position, dtype=float)
    v, z = np.full(6, 0.01), np.zeros(6)
    ctrl.reset(q)
    ctrl.step(q, v, q, z, z)
    z2, z3, tau = ctrl.z2.copy(), ctrl.z3.copy(), ctrl.out.tau.copy()
    ctrl.step(q, v, q, z, z, periods=4)
    # the tick's observer state: three periods on open loop under tau, before this tick's update
    expected = z2 + 3 * H * (model.aba(q, v, tau) + z3)
    np.testing.assert_allclose(ctrl.out.z2, expected, rtol=1e-12, atol=1e-12)
    assert np.array_equal(ctrl.out.z3, z3)


def _dem_after_one_tick_at_rest(model):
    """dem-ftsmc reset at the initial pose and stepped once there: (controller, pose, zeros)."""
    ctrl = Controller.from_config(B.CFG, model, law="dem-ftsmc")
    q = np.array(B.CFG.robot.initial_position, dtype=float)
    z = np.zeros(6)
    ctrl.reset(q)
    ctrl.step(q, z, q, z, z)
    return ctrl, q, z


def test_dem_differences_over_the_elapsed_time_and_drops_its_estimate_on_a_stale_joint(model):
    ctrl, q, z = _dem_after_one_tick_at_rest(model)
    own = ctrl.own   # the DEM's own state rows (dem_kernels.STATE)
    e2prev, arprev, driftprev = (own[r].copy() for r in (DK.E2PREV, DK.ARPREV, DK.DRIFTPREV))
    v = np.full(6, 0.02)
    stale = np.array([False] * 5 + [True])
    ctrl.step(q, v, q, z, z, periods=3, stale=stale)
    # eq. 32 over 3 h: (e2(k-1) - e2(k)) / 3h + ẍr(k-1) - drift(k-1), e2 = 0 - v
    expected = (e2prev - (-v)) / (3 * H) + arprev - driftprev
    np.testing.assert_allclose(ctrl.out.z3[:5], expected[:5], rtol=1e-12)
    assert ctrl.out.z3[5] == 0.0
    # and keeps the e2 eq. 7 predicts for the stale joint: e2 + 3h (ẍr − drift − 0)
    assert own[DK.E2PREV, 5] == pytest.approx(e2prev[5] + 3 * H * (arprev[5] - driftprev[5]), rel=1e-12)


def test_dem_after_stale_ticks_takes_eq32_over_the_whole_blind_time(model):
    ctrl, q, z = _dem_after_one_tick_at_rest(model)
    own, stale = ctrl.own, np.array([False] * 5 + [True])
    ctrl.step(q, z, q, z, z, stale=stale)
    ctrl.step(q, z, q, z, z, stale=stale)
    assert own[DK.BLINDT, 5] == pytest.approx(2 * H, rel=1e-12)
    e2pred, arprev, driftprev = (own[r, 5].copy() for r in (DK.E2PREV, DK.ARPREV, DK.DRIFTPREV))
    v = np.full(6, 0.02)
    ctrl.step(q, v, q, z, z)
    # 3 h blind: (e2 predicted − e2)/3h + (h/3h)(ẍr − drift)(k−1), e2 = −v; divided by h it was 3x
    assert ctrl.out.z3[5] == pytest.approx((e2pred - (-v[5])) / (3 * H) + (arprev - driftprev) / 3, rel=1e-12)
    assert own[DK.BLINDT, 5] == 0.0


def test_dem_with_the_acting_torque_keeps_the_drift_of_the_torque_the_drive_applies(model):
    """dem.torque acting with the 1-tick delay: eq. 32's f + M⁻¹τ is of the previous tick's output."""
    ctrl = Controller.from_config(B.CFG, model, law="dem-ftsmc", gains="tuned-dem-ftsmc")
    paper = Controller.from_config(B.CFG, model, law="dem-ftsmc")
    q = np.array(B.CFG.robot.initial_position, dtype=float)
    v, z = np.full(6, 0.01), np.zeros(6)
    for c in (ctrl, paper):
        c.reset(q)
        c.step(q, v, q, z, z)
    # tick 0: the torque acting over [0, 1] is the gravity hold the drives start with
    np.testing.assert_allclose(ctrl.own[DK.DRIFTPREV], model.aba(q, v, model.gravity(q)), rtol=1e-12, atol=1e-12)
    tau0 = ctrl.out.tau.copy()
    ctrl.step(q, v, q + 1e-3, z, z)
    np.testing.assert_allclose(ctrl.own[DK.DRIFTPREV], model.aba(q, v, tau0), rtol=1e-12, atol=1e-12)
    # the paper's eq. 32 (no dem key) keeps its own tick's torque
    np.testing.assert_allclose(paper.own[DK.DRIFTPREV], model.aba(q, v, paper.out.tau), rtol=1e-12, atol=1e-12)
