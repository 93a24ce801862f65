# Default configuration: the paper's set-up on the simulated plant (the main job of `make run`).
# Reference of every key: docs/configuration.md.

# The identified linear model (paper eq. 2): what the controllers are designed on.
model:
  gravity: 0.8185     # d_S·m·g/J_p [1/s²]
  damping: 0.0503     # k_d/J_p [1/s]
  input_gain: 0.0682  # 2·k_u [rad/(s²·V)]

backend: sim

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
