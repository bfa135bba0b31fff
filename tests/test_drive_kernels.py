"""The drive layer's compiled per-tick conversions, against values worked out by hand."""

from __future__ import annotations

import numpy as np

from stoftsmc_drivers.cia402 import rt_kernels as K


def test_torque_to_permille_rounds_clamps_and_zeroes_non_finite():
    # amp_per_nm 0.1 A/N·m, limit 5 A, 100 ‰ per A (kt / rated torque · 1000)
    tau = np.array([12.34, 1000.0, -1000.0, np.nan, np.inf, 0.0125])
    amp, lim, ppa = np.full(6, 0.1), np.full(6, 5.0), np.full(6, 100.0)
    permille, current = np.zeros(6), np.zeros(6)
    K.torque_to_permille(tau, amp, lim, ppa, permille, current)
    # 12.34 · 0.1 = 1.234 A -> 123.4 ‰ -> 123; ±1000 N·m -> ±100 A clamped at ±5 A -> ±500 ‰;
    # NaN, inf -> 0; 0.0125 · 0.1 · 100 = 0.125 ‰ -> 0 (half to even at 0.5 too)
    assert permille.tolist() == [123.0, 500.0, -500.0, 0.0, 0.0, 0.0]
    assert current.tolist() == [1.23, 5.0, -5.0, 0.0, 0.0, 0.0]


def test_torque_to_permille_saturates_at_int16():
    permille, current = np.zeros(2), np.zeros(2)
    # a limit beyond what 0x6071 can carry: 400 A · 100 ‰/A = 40000 ‰ -> 32767
    K.torque_to_permille(np.array([4000.0, -4000.0]), np.full(2, 0.1), np.full(2, 1000.0), np.full(2, 100.0),
                         permille, current)
    assert permille.tolist() == [32767.0, -32768.0]
    assert current.tolist() == [327.67, -327.68]


def test_decode_counts_and_statusword():
    pos = np.array([1000, 3000], dtype=np.int64)
    vel = np.array([-524288, 0], dtype=np.int64)
    k = np.full(2, 2 * np.pi / 2**19)
    q, v = np.zeros(2), np.zeros(2)
    en, fa = np.zeros(2, dtype=bool), np.zeros(2, dtype=bool)
    # 0x0637: Operation Enabled (x01x 0111, bit 9 remote set); 0x0218: Fault (x0xx 1000)
    K.decode(pos, vel, np.array([1000, 1000], dtype=np.int64), k, np.array([0x0637, 0x0218], dtype=np.uint16),
             q, v, en, fa)
    assert q.tolist() == [0.0, 2000 * 2 * np.pi / 2**19]
    assert v.tolist() == [-2 * np.pi, 0.0]
    assert en.tolist() == [True, False] and fa.tolist() == [False, True]
    # Fault Reaction Active (x0xx 1111) is a fault; Quick Stop Active (x00x 0111) is neither
    K.decode(pos, vel, pos, k, np.array([0x020F, 0x0207], dtype=np.uint16), q, v, en, fa)
    assert en.tolist() == [False, False] and fa.tolist() == [True, False]


def test_heartbeat_check_times_out_latches_and_watches_the_state():
    last = np.array([0, 900, 1000], dtype=np.int64)
    state = np.array([5, 5, 127], dtype=np.int64)            # Operational, Operational, Pre-operational
    armed = np.array([True, True, True])
    ok = np.ones(3, dtype=bool)
    lost = np.zeros(3, dtype=np.int64)
    alive = np.zeros(3, dtype=bool)
    K.heartbeat_check(1100, last, state, armed, ok, lost, 1000, 5, alive)
    # drive 0: 1100 ns old > 1000 -> lost by age; drive 1: 200 ns, fine; drive 2: armed, not Operational
    assert alive.tolist() == [False, True, False]
    assert ok.tolist() == [False, True, False] and lost.tolist() == [1100, 0, 0]
    last[0] = 1100                                            # a late heartbeat does not revive it
    K.heartbeat_check(1200, last, state, armed, ok, lost, 1000, 5, alive)
    assert alive.tolist() == [False, True, False] and lost.tolist() == [1100, 0, 0]
