# The default simulated bench with an unbalanced beam (the paper's robustness test, §IV): a constant
# 0.1 rad/s² imbalance, so the beam rests at about 7° at 0 V. Used to compare the PPO policies
# (docs/ppo.md): aero2-eval --config train/configs/sim_unbalanced.yaml --controller ppo --out DIR
model:
  gravity: 0.8185
  damping: 0.0503
  input_gain: 0.0682
backend: sim
loop:
  base_period_ms: 2
  voltage_limit: 24
  pitch_limit_deg: 60
plant:
  voltage_limit: 24
  encoder_counts_per_rev: 2048
  noise_std_deg: 0
  imbalance: 0.1
  stops_deg: [-62, 62]
  dead_zone_v: 0
  seed: 1
controller: ppo
controllers:
  ppo:
    policy: ../../policies/ppo_paper.safetensors
    period_ms: 100
