# stoftsmc demo configuration: the UR5 of config/ur5.yaml behind six simulated CiA 402
# drives on the built-in bus (`localcan`, a python-can interface of this package: Unix
# datagram sockets between the processes, no CAN hardware, kernel module or root needed). `stoftsmc demo` runs exactly this; by hand, in two shells:
#     stoftsmc simdrive --config config/demo.yaml
#     stoftsmc run --config config/demo.yaml --duration 10 --case I   (no --case: it holds the pose)
# Units are SI throughout: rad, rad/s, N·m, A, s.
#
# `base: ur5.yaml` starts from config/ur5.yaml and merges this file on top, key by key
# (mappings merge recursively; lists and values replace; `key: null` removes an inherited key).

base: ur5.yaml

robot:
  # The drives' reflected rotor inertia in the law's M(q): at the wrists 0.045 kg·m² of rotor on
  # 0.017 kg·m² of link at the start pose, a true inertia 3.6x the URDF's. Without it the STO must absorb the
  # missing inertia·acceleration as disturbance and joint 6 has no margin for one more tick of
  # delay (offline Case I, 6 s, delay 2 ticks: J6 MAXE 0.73 deg without, 0.011 deg with).
  armature: [0.6, 0.6, 0.6, 0.045, 0.045, 0.045]   # kg·m²; the plant's motor_inertia (catalogue values)

# 1 ms, the paper's sampling period, with ur5.yaml's `tuned` gains: on localcan the lockstep
# exchange with the simulated drive takes ~0.35 ms median (bench/loop_bench.py).
h: 0.001          # s, control period

# A law's own set beside ur5.yaml's (`tuned` itself is unchanged, so every other law is too): law L
# runs `tuned-L` with `--gains tuned-L` (compare: `--per-law-gains tuned-`); tests/helpers/bursts.py
# and `check-config` [6] take it for L.
gains:
  tuned-sto-lsmc:
    # `tuned` with LSMC's C1 300 -> 100, for the drives' 1-tick actuation delay: the linear loop's
    # lightly damped pole pair (85 Hz) goes from spectral radius 0.9530 to 0.9126 (check-config [6],
    # lambda 0.9; d = 2: 1.0948 -> 1.0260). At 0.953 joint 6 rang at 2.1-2.4x its nominal torque-change
    # spectrum after 8-tick bursts; at 100 the worst is 1.8x (bench/burst_table.py). C1 150 (0.9253)
    # reached 1.9x, 200 (0.9361) 2.7x on joint 1 after 15 stale ticks.
    sto: {L1: 30.0, L2: 440.0, L3: 0.7, L4: 200.0}
    lsmc: {C1: 100.0}
  tuned-dem-ftsmc:
    # DEM-FTSMC with eq. 32 on the torque that acted (dem.torque: acting, dem_ftsmc.py): on the commanded
    # one no C1 or lambda is stable at the 1-tick delay (radius 1.1672 on `tuned`, the paper's eq. 32 on
    # this drive); on the acting one, with `tuned`'s C2 and alpha and C1 200 -> 150, 0.9114 (d = 0: 0.9,
    # d = 2: not supported). C1 150, not 200, from the bursts (bench/burst_table.py): at 200 a 15-tick
    # stale burst saturated the shoulder 4 ticks more than the nominal run; at 150 none, worst |e1| 50
    # ticks after a burst 1.79x the nominal band (100: 2.2x). The DEM still differences the drive's
    # velocity (filtered, 13-bit motor encoder): its nominal torque changes 33 N·m RMS per tick on joint 1
    # and meets the rate limit on 71 % of ticks; on the true velocity 0.4 N·m and never.
    ftsmc: {C1: 150.0, C2: 2.0, alpha: 0.6666666666666666}
    dem: {torque: acting}

bus:
  # Two channels of three drives: six axes at 1 kHz do not fit one classic 1 Mbit/s bus
  # (at 1 kHz each drive's frames take ~21 % of the bus). With the drive layer's 7-frame layout (SYNC + per drive RPDO1 and TPDO1,
  # statusword TPDO2 on change) three drives per bus are 62 % / 76 % at 1 kHz, just above
  # load_warn (`check-config` warns; config/ur5-socketcan.yaml, the real-bus file, uses three
  # buses of two drives). The built-in bus does not model bandwidth, so the demo keeps two.
  # localcan channels are names (letters, digits, '_', '.', '-'); every process that opens the same name is on that bus. Watch one with
  # `python -m can.logger -i localcan -c can0` or `python -m can.viewer -i localcan -c can0`.
  # interface: udp_multicast takes multicast groups as channels (e.g. 239.74.163.2); for
  # SocketCAN set interface: socketcan and channel: can0 / can1 (or vcan0 / vcan1);
  # `stoftsmc install-systemd` writes their systemd-networkd files.
  interface: localcan
  protocol: cia402             # drive protocol (stoftsmc_drivers/protocols.py); its settings under `cia402:`
  cia402:
    statusword: on_change      # 0x6041 in TPDO2 on change (inhibit below) | every_sync (one more frame/drive/tick)
    statusword_inhibit_ms: 1.0 # ms between two statusword TPDO2 of a drive, 0.1 ms steps (0x1801:03)
    # feedback dual (the default): position actual from the link encoder, velocity actual from the motor's.
    # The motor encoder's position 0x60E4:01 (TPDO3, 4 B per drive per tick) is not mapped: no shipped law
    # reads it, and with it three drives per channel need 104 % of a 1 Mbit/s bus at 1 kHz, worst case.
    motor_position_pdo: false
    # 0x1007: a SYNC later than h + this is lost (drive-side sync error, fault). 30 ms, not the
    # default 5: this shared 2-core VM stalls processes for up to ~14 ms; a real PC keeps 5.
    sync_window_ms: 30
  channels:
    can0: {channel: can0, bitrate: 1000000}
    can1: {channel: can1, bitrate: 1000000}
  heartbeat_producer_ms: 100   # drives' heartbeat and the master's own, ms
  heartbeat_consumer_ms: 300   # drives fault (0x6007 = 1) when the master is silent this long, and the
                               # master faults when a drive's heartbeat is (or it leaves Operational), ms
  brake: {engage_s: 0.03, release_s: 0.06}   # s, holding brakes (a number or six), run by each drive
  sdo_timeout: 0.5             # s per SDO request during configure
  drives:                      # joint order; shoulder/elbow: 0.11 N·m/A motors, wrists 0.05 N·m/A
    - {channel: can0, node_id: 1, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can0, node_id: 2, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can0, node_id: 3, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can1, node_id: 1, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}
    - {channel: can1, node_id: 2, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}
    - {channel: can1, node_id: 3, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}

# The simulated drive's bus (`stoftsmc simdrive` only; the daemon ignores it). Off unless set;
# the simdrive options --drop-probability, --drop-burst N/M, --delay-probability, --delay-ms,
# --error-frame-probability, --error-frame-every and --lossy-seed override these keys.
# sim:
#   lossy:
#     drop_probability: 0.0        # each drive's TPDOs of a SYNC lost with this probability
#     burst: {length: 4, every: 250}   # every drive's TPDOs lost 4 SYNCs out of every 250
#     delay: {probability: 0.0, ms: 1.0}   # a drive's TPDOs sent this late (past the feedback deadline)
#     error_frames: {probability: 0.0, every: null}   # error frames on each channel, per SYNC or every N
#     seed: null                   # of the losses; null = the config's seed

safety:
  # 30, not the default 3: this shared VM stalls processes for up to ~14 ms (cyclictest max,
  # bench/loop_bench.py), 14 ticks at 1 ms; a real controller PC keeps the default.
  feedback_missing_ticks: 30 # fault after this many consecutive ticks without feedback from a drive
                             # (overrun_ticks, stop_ramp_s: ur5.yaml's)

# `stoftsmc demo --via-port` sends Case I as follow waypoints: its wrist reaches 1.01 rad/s, so the
# motion maxima here are the arm's (the demo's own move_to asks for gentler limits)
control:
  max_velocity: 3.0
  max_acceleration: 20.0
  max_jerk: 500.0
