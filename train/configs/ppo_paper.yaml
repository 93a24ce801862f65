# PPO as in the paper (§III-C): Stable-Baselines3's defaults, observation (Δ, θ_t − θ_{t−1}, θ) in radians,
# reward −|Δ|, action every 0.1 s, episodes = the 80-s profile. Reproduces policies/ppo_paper.safetensors
# (command in policies/README.md). Every key: docs/ppo.md.
system: ../../configs/sim.yaml   # model:, plant: and loop: come from here

environment:
  observation: [delta_rad, pitch_step_rad, pitch_rad]
  period_ms: 100
  episode_s: 80
  reference: paper_80s
  action_bounds: [-1, 1]   # the policy's action space (SB3 recommends a normalised one) ...
  action_scale_v: 24       # ... scaled to ±24 V
  reward:
    abs_error: 1
    overshoot: 0
    action_change: 0

ppo:
  n_envs: 8          # 8 × 256 = SB3's 2048-sample rollout (n_steps: 2048 with one environment)
  n_steps: 256
  batch_size: 64
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0
  vf_coef: 0.5
  max_grad_norm: 0.5
  adam_eps: 1.0e-5
  log_std_init: 0
  net_arch:
    pi: [64, 64]
    vf: [64, 64]
