# The paper's set-up with the plant on a CAN bus (docs/can.md): aero2d drives it through the `can` backend, and
# the same file runs the simulated plant node on the other end:
#   ip link add dev vcan0 type vcan && ip link set up vcan0     # once, as root, on a machine with CAN support
#   build/bin/aero2-plant --config configs/can.yaml &            # the plant node on vcan0
#   build/bin/aero2d --config configs/can.yaml                    # the controller
# Without kernel CAN support use a named seqpacket socket instead (same frames): set link: seqpacket and
# seqpacket_path, or pass aero2-plant --seqpacket PATH.

# The identified linear model (paper eq. 2): what the controllers are designed on.
model:
  gravity: 0.8185     # d_S·m·g/J_p [1/s²]
  damping: 0.0503     # k_d/J_p [1/s]
  input_gain: 0.0682  # 2·k_u [rad/(s²·V)]

backend: can

loop:
  base_period_ms: 2
  voltage_limit: 24     # safety clamp [V]
  pitch_limit_deg: 60   # soft limit: beyond it, 0 V and fault

# The simulated bench (sim_backend). Without `model:` here the plant is the design model.
plant:
  voltage_limit: 24
  encoder_counts_per_rev: 2048   # the paper's ≈0.18° resolution (the Aero 2 manual says 2880)
  noise_std_deg: 0
  imbalance: 0                   # constant angular acceleration [rad/s²]; the paper's unbalanced beam
  stops_deg: [-62, 62]
  dead_zone_v: 0
  seed: 1

controller: lqi

controllers:
  lqi:
    period_ms: 2
    Q: [10, 1, 100]
    R: 0.001
    rate_estimator: observer
    observer_poles: [-4, -5, -6]
  # Other controllers take their defaults (configs/sim.yaml lists their keys).

# The CAN link and frame map (docs/can.md has the byte layout). Both aero2d and aero2-plant read this section.
can:
  link: socketcan            # socketcan | seqpacket
  interface: vcan0           # link: socketcan
  # seqpacket_path: /run/aero2/plant.sock   # link: seqpacket: aero2-plant listens here, the backend connects
  timing: realtime           # realtime (plant on its own clock) | lockstep (one base period per command)
  connect_timeout_ms: 2000   # configure(): how long to wait for the plant's first answer
  lost_plant_ticks: 5        # realtime: no measurement for this many base ticks → safe state
  heartbeat_period_ms: 100
  heartbeat_timeout_ms: 350
  lockstep_timeout_ms: 1000
  extended_ids: false
  byte_order: little
  ids:
    command: 0x202               # controller → plant
    measurement: 0x182           # plant → controller
    controller_heartbeat: 0x701
    plant_heartbeat: 0x702
  scaling:
    voltage_v_per_bit: 0.001     # int16
    rate_rad_s_per_bit: 0.001    # int16, 0x8000 = no rate
    pitch_counts_per_rev: 2048   # int32 counts; must match the encoder (plant.encoder_counts_per_rev)
  plant:                         # aero2-plant only
    period_ms: 2
    command_timeout_ms: 50       # realtime: no command for this long → 0 V
    send_rate: false

# A physical backend: aero2d starts disarmed (0 V, amplifiers off) and latches faults until
# `aero2ctl reset`; `aero2ctl arm` runs the controller (docs/daemon.md). false is the default for can.
daemon:
  arm_at_start: false
