# The training configuration of the tests' training sweeps (tests/sweep/train-small.yaml): the paper's PPO on
# 20-s episodes with 4 × 128-step rollouts, so that a few thousand steps train in well under a second. The
# policy it makes after such a budget is not a good controller; the sweep machinery is what is tested.
system: ../../configs/sim.yaml
environment: {episode_s: 20}
ppo: {n_envs: 4, n_steps: 128}
