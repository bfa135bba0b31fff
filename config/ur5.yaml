# stoftsmc configuration: Universal Robots UR5 at 1 kHz.
# Units are SI throughout: rad, rad/s, N·m, A, s. Per-joint values may be given
# as one number (used for all six joints) or as a list of six.
# `stoftsmc check-config config/ur5.yaml` (or `--config ur5`) validates this file (every
# error at once) and prints the gain theory (Theorem 1, Lemma 1, eq. 29 and 35) and the CAN
# bus budget; `stoftsmc check-config --schema` prints its JSON Schema for editors. Unknown
# keys are errors.

h: 0.001          # s, control period (the paper's sampling period)
seed: 1           # seeds the plant's measurement noise; same seed -> identical runs

robot:
  urdf: ur5                 # "ur5" = the UR5 shipped in the package (no meshes), or a path to any URDF
  torque_limit: null        # N·m; null = the URDF effort limits (150,150,150,28,28,28)
  # N·m/s: the most the law's torque may change per second, applied in its output stage every tick
  # (times the real time since its last output, so a tick after skipped ones may move further) and
  # flagged per joint in the log (bits 24-29), counted in the run report. null = from the drives'
  # ratings in bus.drives: the rated joint torque (rated_torque x gear_ratio x efficiency, the
  # drive's 0x6076 on the joint side) per millisecond, a step a CSx drive's current loop
  # (>= 1 kHz) follows within the tick; demo.yaml: 45.5 N·m/ms at joints 1-3, 9.1 at the wrists.
  # Without a bus section (this file's offline simulator, the paper's eq. 5 plant) null = none.
  torque_rate_limit: null
  velocity_limit: null      # rad/s; null = the URDF velocity limits
  soft_lower: null          # rad; null = the URDF position limits
  soft_upper: null
  initial_position: [0.0, -1.2, 1.4, -1.6, -1.57, 0.0]   # rad, where every case starts
  # kg·m² per joint, joint side: the drives' rotor + gear inertia × ratio², added to the diagonal
  # of the law's M(q). null here: the paper comparison (docs/results.md) gives the law the URDF's
  # links alone; demo.yaml and ur5-socketcan.yaml set the drives' catalogue values.
  armature: null
  # The controller's model of the joints' gears (two-mass joints), separate from the plant's true values
  # below: harmonic-drive stiffness (N·m/rad, catalogue K1-K2 values of the size 25 class for joints 1-3,
  # size 14 for 4-6) and the reflected motor-side inertia (kg·m², wave generator + rotor x ratio 101²).
  # With them, and a plant whose joints are elastic (or no plant: a real arm), controller.law auto is
  # sto-ftsmc-ej (docs/elastic-joints.md). null: rigid joints.
  joint_stiffness: [2.5e+4, 2.5e+4, 2.5e+4, 5.0e+3, 5.0e+3, 5.0e+3]
  motor_inertia: [0.6, 0.6, 0.6, 0.045, 0.045, 0.045]

controller:
  # auto | sto-ftsmc | sto-lsmc | dem-ftsmc | sto-ftsmc-dc | sto-lsmc-dc | sto-ftsmc-ej | pd-gravity |
  # computed-torque; auto = sto-ftsmc-ej (elastic joints, docs/elastic-joints.md) when robot.joint_stiffness
  # is set and the joints are elastic (plant.elastic_joints, or no plant), else sto-ftsmc-dc
  # (delay-compensated, docs/delay-compensation.md) when actuation_delay_ticks >= 1, else the paper's sto-ftsmc
  law: auto
  gains: tuned              # a gain set below
  velocity_source: drive    # drive (velocity actual) | difference (of positions) | observer (STO z2)
  # λ in s(k+1) = λ·s(k); 0 is the paper's s(k+1) = 0 (eq. 22). With the drive's 1-tick delay
  # (plant.profile realistic) λ = 0 is unstable with the STO (`check-config` [6]); 0.9 is stable.
  relaxation: 0.9
  # Ticks from computing a torque to the drive applying it: CiA 402 cyclic synchronous modes apply
  # the setpoint received after SYNC k at SYNC k+1 -> 1. The compensated laws predict over it.
  # (plant.actuation_delay_ticks is the simulated arm's; a real arm has no plant section.)
  actuation_delay_ticks: 1

# A gain set holds one section per key a law reads: sto (STO-FTSMC, STO-LSMC and their -dc), ftsmc (STO-FTSMC,
# STO-FTSMC-DC, DEM-FTSMC), lsmc (STO-LSMC, STO-LSMC-DC), pd (pd-gravity), ctc (computed-torque). A set may omit the keys of
# laws it is never run with; running a law on a set without its keys is an error naming the key.
gains:
  paper:                    # Table 1 of the paper, exactly
    sto: {L1: 300.0, L2: 4.4e4, L3: 0.3, L4: 30.0}
    ftsmc: {C1: 400.0, C2: 30.0, alpha: 0.6666666666666666}
    lsmc: {C1: [430.0, 430.0, 320.0, 220.0, 220.0, 220.0]}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}
  tuned:                    # for the simulated UR5 (default); its history in docs/results.md
    # Fairness as in Table 1: STO gains shared by STO-FTSMC and STO-LSMC; C1, C2, alpha shared by
    # STO-FTSMC and DEM-FTSMC; LSMC's own C1 chosen by the same criterion as FTSMC's (C1, C2):
    # min sum over Cases I-III and joints of (MAE + MAXE), subject to < 1 % saturated ticks and
    # chatter (RMS dtau) <= 10 % of each joint's torque limit; Theorem 1's spectral condition must
    # hold at h = 1 ms and 2 ms so `stoftsmc order` can sweep h.
    # The STO's linear gains were then softened for the realistic plant (L3 1.0 -> 0.7, L4 400 -> 200):
    # they carry the drive velocity's noise into z3 and the torque (Case I chatter on joints 1-3 with
    # sto-ftsmc-dc: 12.6/15.2/7.0 -> 7.0/8.4/3.9 N·m, MAE 0.0012-0.0031 deg as before; radius of A,
    # eq. 13: 0.71 at 1 ms, 0.84 at 2 ms). `stoftsmc tune` writes other sets beside this one.
    sto: {L1: 30.0, L2: 440.0, L3: 0.7, L4: 200.0}
    ftsmc: {C1: 200.0, C2: 2.0, alpha: 0.6666666666666666}
    lsmc: {C1: 300.0}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}
    # sto-ftsmc-ej (docs/elastic-joints.md): the observer ~10x below `sto` so its bandwidth sits below the
    # joints' 30-50 Hz resonance, a softer surface, the fast damping on motor - link velocity (N·m·s/rad),
    # the link velocity's low-pass, and its own lambda (0.9 diverges with the plant's motor inertia at 2x).
    elastic: {L1: 3.0, L2: 30.0, L3: 0.05, L4: 2.0, C1: 80.0, C2: 1.0, alpha: 0.6666666666666666,
              Kf: [150.0, 150.0, 150.0, 15.0, 15.0, 10.0], link_filter_hz: 300.0, relaxation: 0.97}
    # sto-ftsmc-ej-motor (motor encoder only, bus.cia402.feedback motor): elastic's gains, the link filter at
    # 40 Hz, below the resonance, so that the motor velocity's high-passed part is what the damping sees
    elastic_motor: {L1: 3.0, L2: 30.0, L3: 0.05, L4: 2.0, C1: 80.0, C2: 1.0, alpha: 0.6666666666666666,
                    Kf: [150.0, 150.0, 150.0, 15.0, 15.0, 10.0], link_filter_hz: 40.0, relaxation: 0.97}
  tuned-5ms:                # `tuned` at h = 5 ms with the same per-tick gains: h·L1, h·L2, L3, h·L4
    # (the observer's A, eq. 13, and its radius 0.71 unchanged), h·C1, h·C2 (eq. 27's per-tick
    # contraction) and LSMC's h·C1; PD and computed torque are continuous-time gains, unchanged.
    # For a bus that cannot carry a 1 kHz lockstep exchange (e.g. python-can udp_multicast).
    sto: {L1: 6.0, L2: 88.0, L3: 0.7, L4: 40.0}
    ftsmc: {C1: 40.0, C2: 0.4, alpha: 0.6666666666666666}
    lsmc: {C1: 60.0}
    pd: {Kp: [2000.0, 2000.0, 1500.0, 300.0, 300.0, 100.0], Kd: [150.0, 150.0, 100.0, 10.0, 10.0, 3.0]}
    ctc: {Kp: 400.0, Kd: 40.0}

plant:                      # the simulated "true" arm; the controller never sees these
  # realistic: the drive chain and arm effects below (default of sim, compare, simdrive, demo);
  # ideal: the rigid arm driven by exactly the commanded torque, no delay (the paper's eq. 5 plant)
  profile: realistic
  integrator: continuous    # continuous (substeps, zero-order-hold torque) | discrete (eq. 5; ideal only)
  substeps: 10              # integrator steps per control tick (0.1 ms at h = 1 ms)
  mass_scale: 1.2           # per link, true mass / URDF mass (20 % model error)
  inertia_scale: 1.2        # per link, true rotational inertia / URDF inertia
  # Friction. ideal: at the joint, viscous + smooth (tanh) Coulomb. realistic: at the motor side,
  # viscous + Coulomb with a Stribeck peak, taken implicitly (exact stick below breakaway).
  viscous: [0.8, 0.8, 0.5, 0.1, 0.1, 0.05]     # N·m·s/rad
  coulomb: [2.0, 2.0, 1.5, 0.4, 0.4, 0.2]      # N·m, kinetic; 0.7-1.4 % of the joints' torque limits
  coulomb_velocity: 0.01    # rad/s, width of the ideal profile's tanh Coulomb friction
  stiction: [3.0, 3.0, 2.2, 0.6, 0.6, 0.3]     # N·m, breakaway: an assumed 1.5x the kinetic level
                            # (null = no Stribeck peak, breakaway = coulomb)
  stribeck_velocity: 0.01   # rad/s, width of the Stribeck peak (breakaway -> kinetic), assumed
  encoder_counts_per_rev: 524288               # 19-bit absolute encoder (position actual)
  position_noise: 0.0       # rad, std of added position noise (beyond quantization)
  velocity_noise: 0.001     # rad/s, std of noise added to the drives' velocity-actual
  # CSx timing: a CiA 402 drive applies the setpoint received after SYNC k at SYNC k+1.
  # Default 1 tick (realistic), 0 (ideal); set to override either profile.
  actuation_delay_ticks: null
  # Drive torque loop as a first-order lag; servo drives' current loops close at 0.5-2 kHz.
  current_bandwidth_hz: 1000.0
  # Motor-side inertia reflected through the gear (kg·m², x ratio²): wave generator + rotor of a
  # harmonic drive of ratio 101, ~0.55e-4 kg·m² for the 150 N·m joints (gear size 25 class) and
  # ~0.045e-4 for the 28 N·m wrists (size 14 class), from catalogue moments of inertia. The rigid laws'
  # M(q) has it only with robot.armature (null here: the URDF; demo.yaml sets it); sto-ftsmc-ej's model
  # has robot.motor_inertia.
  motor_inertia: [0.6, 0.6, 0.6, 0.045, 0.045, 0.045]
  # Two-mass joints (spring + damper between motor and link), as a real arm's harmonic drives are.
  # null = the profile's: on in realistic, off (rigid) in ideal. Above the joint resonance the torque
  # moves the motor inertia alone, so the rigid equivalent-control laws (loop gain ~M/Jm > 2 there)
  # chatter at the limits on it; sto-ftsmc-ej does not (docs/elastic-joints.md). q is the link; what
  # the drives measure of it is bus.cia402.feedback (dual without a bus section).
  elastic_joints: null
  joint_stiffness: [2.5e+4, 2.5e+4, 2.5e+4, 5.0e+3, 5.0e+3, 5.0e+3]  # N·m/rad: harmonic-drive
                            # catalogue K1-K2 (low/middle torque) values, size 25 and size 14 class
  joint_damping: [20.0, 20.0, 20.0, 1.5, 1.5, 1.5]  # N·m·s/rad: 5-10 % of critical at q0, assumed
  # The drive's velocity-actual: filtered = the motor encoder differenced every substep and
  # low-passed (as a drive computes it); ideal = the true velocity (plus velocity_noise).
  velocity_estimate: filtered
  velocity_filter_hz: 500.0 # Hz, the drive's velocity filter (first order), assumed: half the
                            # current-loop bandwidth
  motor_encoder_counts_per_rev: 827392         # per joint turn: an assumed 13-bit motor encoder x gear 101
  torque_ripple: 0.0        # fraction of the torque (optional; 0.01-0.03 for PM servo motors)
  torque_ripple_periods: 0.0  # ripple periods per joint turn (e.g. 6 x pole pairs x gear ratio)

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
  extrapolate_stale_s: 0.01  # s, a stale joint's last sample moved on at its velocity at most this long
                             # (then held; 0 = the last sample itself); past it a law without the
                             # STO holds the joint's torque until a fresh sample
  stop_ramp_s: 0.2           # s, current ramp to zero on a controlled stop (after the brakes hold)
  stop_hold_tolerance: 1.0e-4  # rad, a controlled stop holds until every |e1| is this small, then brakes
  stop_hold_max_s: 0.5       # s, ... or until this long has passed
  # true: the daemon times the drives' exchange over 240 paced rounds before enable (power off,
  # brakes closed; 0.24 s at 1 ms) and the brakes-release rounds and, when its p99 is above the
  # feedback deadline (--feedback-deadline x h), does not start the motion (one line with the
  # figures, exit 1, the arm held while the brakes close); false: start anyway
  start_exchange_check: true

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

control:                     # the command port (docs/command-port.md); every key optional, these are the defaults
  socket: null               # Unix socket path (null: no port unless `run --control PATH` or systemd passes one)
  operators: []              # who may move, reset, change gains, shut down: uid:N, gid:N, user:NAME, group:NAME
                             #   (SO_PEERCRED of the client); empty: the daemon's own uid. Anyone may read state.
  on_disconnect: hold        # the motion lease holder left: hold (stop within the limits) or finish its motion
  stream_timeout_ms: 100     # ms, stream's deadman: no new setpoint this long -> decelerate and hold
  max_velocity: 1.0          # rad/s, the most a motion may use (per joint, or one for all)
  max_acceleration: 4.0      # rad/s²
  max_jerk: 40.0             # rad/s³

telemetry:                   # live view (extra telemetry: foxglove-sdk); off unless foxglove is set
  foxglove: null             # e.g. {host: 127.0.0.1, port: 8765, rate_hz: 50}: a Foxglove WebSocket server with
                             #   /joint_states, /stoftsmc/cycle (at rate_hz), /stoftsmc/events, /rosout

realtime:                    # the daemon's helper threads beside the loop (docs/command-port.md)
  helper_priority: 1         # SCHED_FIFO priority of the command port's, the live view's, the heartbeat's and
                             #   the SDO set-up's threads, below the loop's (run --rt-priority, 50; check-config
                             #   refuses one not below its --rt-priority, as run does), off its --cpu. At normal
                             #   policy a helper preempted by another process while it held the GIL made the
                             #   loop wake late (p99 2.4 ms with clients; 0.3 ms at 1). The port and the live
                             #   view cap their own CPU at 25 % of each second, so a flooding client takes no
                             #   more from the normal processes. 0: normal policy. Refused (no privilege) or
                             #   with --rt-priority 0: normal policy.
