# stoftsmc deployment configuration: the UR5 of config/ur5.yaml at h = 1 ms behind six CiA 402
# drives on SocketCAN. This is the file the systemd unit runs (`stoftsmc install-systemd --config
# config/ur5-socketcan.yaml` installs it as /etc/stoftsmc/config.yaml and writes one networkd file
# per link below). Check it with `stoftsmc check-config --config config/ur5-socketcan.yaml`.
# Units are SI throughout: rad, rad/s, N·m, A, s.
#
# `base: ur5.yaml` starts from config/ur5.yaml (h = 1 ms, the `tuned` gains, safety, log) and
# merges this file on top, key by key (mappings merge recursively; lists and values replace).

base: ur5.yaml

robot:
  # The drives' reflected rotor inertia in the law's M(q): at the wrists 0.045 kg·m² of rotor on
  # 0.017 kg·m² of link at the start pose, a true inertia 3.6x the URDF's. Without it the STO must absorb the
  # missing inertia·acceleration as disturbance and joint 6 has no margin for one more tick of
  # delay (offline Case I, 6 s, delay 2 ticks: J6 MAXE 0.73 deg without, 0.011 deg with).
  armature: [0.6, 0.6, 0.6, 0.045, 0.045, 0.045]   # kg·m²; the plant's motor_inertia (catalogue values)

bus:
  interface: socketcan
  protocol: cia402
  cia402:
    statusword: on_change      # 0x6041 in TPDO2 only on change: 5 frames a tick per bus, not 7
    statusword_inhibit_ms: 1.0 # ms between two statusword TPDO2 of a drive (0x1801:03)
    # dual: 0x6064 from the output (link) encoder, 0x606C from the motor encoder through the gear
    # (what sto-ftsmc-ej, the default with ur5.yaml's elastic joints, needs); link | motor: one encoder
    feedback: dual
    # 0x60E4:01 (the motor encoder) in TPDO3: no shipped law reads it, and with it two drives per bus
    # need 72 % worst case at 1 kHz, above load_warn (52 % without)
    motor_position_pdo: false
  # Three classic 1 Mbit/s buses of two drives each, not two of three. With SYNC (1 B, the counter)
  # + RPDO1 (4 B) + TPDO1 (8 B) per drive, three drives on one bus at 1 kHz are 62 % nominal / 76 %
  # worst-case stuffing, above load_warn (0.7): no margin for the statusword events, heartbeats,
  # EMCYs or an error frame and its retransmission. Two drives per bus are 43 % / 52 %, 68 % worst
  # case with every statusword event in the same tick (check-config).
  # Why not the alternatives:
  # - CAN FD: these drives speak classic CANopen (CiA 301/402); a CANopen FD drive (CiA 1301) uses
  #   other SDO services, and classic frames on an FD-capable link take exactly as long as before.
  # - A smaller PDO layout (position only in TPDO1, velocity by differencing): the law uses the
  #   drive's own velocity estimate (controller.velocity_source: drive); a 4-byte TPDO1 trades it
  #   for a 1 ms difference of a quantised position, and saves only ~12 % of the bus.
  # A third adapter (a 3-channel USB or PCIe CAN card is common) is the cheap, standard fix.
  channels:
    can0: {channel: can0, bitrate: 1000000}   # shoulder pan, shoulder lift
    can1: {channel: can1, bitrate: 1000000}   # elbow, wrist 1
    can2: {channel: can2, bitrate: 1000000}   # wrist 2, wrist 3
  heartbeat_producer_ms: 20    # drives' heartbeat and the master's own, ms (~0.5 % of a bus)
  heartbeat_consumer_ms: 60    # drives take torque off (0x6007 = 1) when the master is silent this long, ms
  sdo_timeout: 0.5             # s per SDO request during configure
  drives:                      # joint order; shoulder/elbow: 0.11 N·m/A motors, wrists 0.05 N·m/A
    - {channel: can0, node_id: 1, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can0, node_id: 2, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can1, node_id: 3, gear_ratio: 101, torque_constant: 0.11, efficiency: 0.9, rated_torque: 0.5, current_limit: 20.0}
    - {channel: can1, node_id: 4, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}
    - {channel: can2, node_id: 5, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}
    - {channel: can2, node_id: 6, gear_ratio: 101, torque_constant: 0.05, efficiency: 0.9, rated_torque: 0.1, current_limit: 8.0}
