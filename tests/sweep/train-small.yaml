# A training sweep for the tests (tests/test_sweep.cpp, slurm_sweep_test.sh): 2 seeds of the tiny training
# configuration at a budget of 2048 steps (4 rollouts), each trained policy then run through the protocol.
base: tiny_train.yaml
train:
  steps: 2048
grid:
  seed: [1, 2]
