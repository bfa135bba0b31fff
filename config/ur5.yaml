# stoftsmc configuration: Universal Robots UR5 at 1 kHz.
# Units are SI throughout: rad, rad/s, N·m, A, s. Per-joint values may be given
# as one number (used for all six joints) or as a list of six.
# `stoftsmc check-config config/ur5.yaml` validates this file and prints the
# gain theory (Theorem 1, Lemma 1, eq. 29 and 35) and the CAN bus budget.

h: 0.001          # s, control period (the paper's sampling period)
seed: 1           # seeds the plant's measurement noise; same seed -> identical runs

robot:
  urdf: ur5                 # "ur5" = example-robot-data's UR5, or a path to any URDF
  torque_limit: null        # N·m; null = the URDF effort limits (150,150,150,28,28,28)
  velocity_limit: null      # rad/s; null = the URDF velocity limits
  soft_lower: null          # rad; null = the URDF position limits
  soft_upper: null
  initial_position: [0.0, -1.2, 1.4, -1.6, -1.57, 0.0]   # rad, where every case starts

controller:
  law: sto-ftsmc            # sto-ftsmc | sto-lsmc | dem-ftsmc | pd-gravity | computed-torque
  gains: tuned              # a gain set below
  velocity_source: drive    # drive (velocity actual) | difference (of positions) | observer (STO z2)
  relaxation: 0.0           # λ in s(k+1) = λ·s(k); 0 is the paper's s(k+1) = 0 (eq. 22)

gains:
  paper:                    # Table 1 of the paper, exactly
    sto: {L1: 300.0, L2: 4.4e4, L3: 0.3, L4: 30.0}
    ftsmc: {C1: 400.0, C2: 30.0, alpha: 0.6666666666666666}
    lsmc: {C1: [430.0, 430.0, 320.0, 220.0, 220.0, 220.0]}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}
  tuned:                    # tuned for the simulated UR5 below by scripts/tune_gains.py (docs/results.md)
    # Fairness as in Table 1: STO gains shared by STO-FTSMC and STO-LSMC; C1, C2, alpha shared by
    # STO-FTSMC and DEM-FTSMC; LSMC's own C1 chosen by the same criterion as FTSMC's (C1, C2):
    # min sum over Cases I-III and joints of (MAE + MAXE), subject to < 1 % saturated ticks and
    # chatter (RMS dtau) <= 10 % of each joint's torque limit; Theorem 1's spectral condition must
    # hold at h = 1 ms and 2 ms (radius of A, eq. 13: 0.63 and 0.89) so `stoftsmc order` can sweep h.
    sto: {L1: 30.0, L2: 440.0, L3: 1.0, L4: 400.0}
    ftsmc: {C1: 200.0, C2: 2.0, alpha: 0.6666666666666666}
    lsmc: {C1: 300.0}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}
  tuned-5ms:                # `tuned` at h = 5 ms with the same per-tick gains: h·L1, h·L2, L3, h·L4
    # (the observer's A, eq. 13, and its radius 0.63 unchanged), h·C1, h·C2 (eq. 27's per-tick
    # contraction) and LSMC's h·C1; PD and computed torque are continuous-time gains, unchanged.
    # config/demo.yaml runs at 5 ms: this host's loopback multicast bus cannot carry a 1 kHz
    # lockstep exchange with the simulated drive (README "The demo").
    sto: {L1: 6.0, L2: 88.0, L3: 1.0, L4: 80.0}
    ftsmc: {C1: 40.0, C2: 0.4, alpha: 0.6666666666666666}
    lsmc: {C1: 60.0}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}

plant:                      # the simulated "true" arm; the controller never sees these
  integrator: continuous    # continuous (substeps, zero-order-hold torque) | discrete (eq. 5)
  substeps: 10              # continuous integrator steps per control tick
  mass_scale: 1.2           # per link, true mass / URDF mass (20 % model error)
  inertia_scale: 1.2        # per link, true rotational inertia / URDF inertia
  viscous: [0.8, 0.8, 0.5, 0.1, 0.1, 0.05]     # N·m·s/rad
  coulomb: [2.0, 2.0, 1.5, 0.4, 0.4, 0.2]      # N·m
  coulomb_velocity: 0.01    # rad/s, width of the smooth (tanh) Coulomb friction
  encoder_counts_per_rev: 524288               # 19-bit absolute encoder
  position_noise: 0.0       # rad, std of added position noise (beyond quantization)
  velocity_noise: 0.001     # rad/s, std of the drives' velocity-actual noise

cases:
  I:                        # tracking a commanded trajectory
    duration: 6.0
    reference: {kind: sinusoid, amplitude: [0.5, 0.4, 0.4, 0.5, 0.5, 0.6], frequency: [0.3, 0.25, 0.3, 0.35, 0.3, 0.4]}
  II:                       # unknown payload picked up at rest
    duration: 6.0
    reference: {kind: hold}
    payload: {mass: 3.0, com: [0.0, 0.0, 0.05], t0: 2.0}
  III:                      # abrupt external force on the tool
    duration: 6.0
    reference: {kind: sinusoid, amplitude: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2], frequency: 0.2}
    external_force: {force: [30.0, 0.0, -40.0], torque: [0.0, 0.0, 0.0], start: 2.0, end: 3.0}

safety:
  feedback_missing_ticks: 3  # fault after this many ticks without feedback from a drive
  overrun_ticks: 50          # fault after this many consecutive overruns
  stop_ramp_s: 0.2           # s, current ramp to zero on a controlled stop

log:                         # the cycle log (MCAP); every key optional, these are the defaults
  level: compact             # compact: inputs + state every tick, the rest rebuilt by replay (~250 B/tick,
                             #   ~21 GB/day at 1 kHz); full: every field every tick (~700 B/tick, ~60 GB/day)
  view_hz: 10                # compact: full records at this rate too (Foxglove plots e1, tau, z3), 0 = none
  rotate_mb: 256             # MB, a new file past this size (null: no size rotation)
  rotate_s: 3600             # s of controller time per file (null: no time rotation)
  max_total_mb: null         # MB the log folder may hold, oldest files deleted first (journald SystemMaxUse=)
  max_age_s: null            # s, files older than this are deleted (journald MaxRetentionSec=)
  min_free_mb: 100           # MB that must stay free: below it the daemon refuses to start,
                             #   and while running on_full applies before a write can fail
  on_full: stop              # stop: controlled stop; drop: keep controlling, stop logging (a log_full event)
  flush_s: 0.25              # s between chunk closes: a killed writer loses at most about this much
  fsync: false               # fsync each chunk (survives a power cut, costs disk latency)
  # On a controller PC under systemd (/var/log/stoftsmc) state sizes that fit the partition, at most
  # 10 % of it; e.g. on a 200 GB partition:
  #   max_total_mb: 20000      # 20 GB: about 22 h of compact 1 kHz logs
  #   max_age_s: 2592000       # 30 days
  #   min_free_mb: 2000        # keep 2 GB for the rest of the system
