# The sweep of `make test`'s Slurm test (slurm_sweep_test.sh): 2 × 2 plants over the two cheap controllers
# (LQI at 2 ms, PPO at 100 ms: a few seconds a task). The acceptance sweep with MPC is
# configs/sweeps/robustness.yaml (docs/sweeps.md).
base: ../../configs/sim.yaml
controllers: [lqi, ppo]
grid:
  plant.imbalance: [0, 0.5]
  plant.noise_std_deg: [0, 0.2]
