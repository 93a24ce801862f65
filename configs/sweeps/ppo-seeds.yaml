# A training study (docs/sweeps.md, "Training sweeps"): the paper's PPO (train/configs/ppo_paper.yaml) for three
# seeds × two weights of the overshoot penalty, each trained for a SHORT budget of 200,000 steps (the paper
# trains 1 M) and then run through the evaluation protocol on the plant it trained on (configs/sim.yaml).
base: ../../train/configs/ppo_paper.yaml   # a training configuration (aero2-train --config)
train:
  steps: 200000                            # aero2-train --steps of every task
grid:
  seed: [1, 2, 3]                          # aero2-train --seed
  environment.reward.overshoot: [0, 1]     # per rad beyond the reference (train/configs/ppo_integral.yaml uses 1)
