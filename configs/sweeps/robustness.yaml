# The acceptance sweep of docs/sweeps.md: the paper's three controllers on 3 × 3 plants, imbalance against
# the encoder noise, the rest of configs/sim.yaml unchanged. 9 tasks; mpc takes ~30 s of CPU per task.
base: ../sim.yaml
controllers: [lqi, mpc, ppo]
grid:
  plant.imbalance: [0, 0.5, 1.0]        # constant angular acceleration [rad/s²]
  plant.noise_std_deg: [0, 0.1, 0.2]    # encoder noise [deg]
