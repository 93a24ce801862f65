# Beyond the paper (its future work, §IV/§V): the paper's observation plus the integral of the error, a reward
# that also penalises overshoot and action fluctuation, and training on beams with random imbalance, so the
# policy can hold zero steady-state error on an unbalanced beam. Reproduces policies/ppo_integral.safetensors
# (command in policies/README.md). Every key: docs/ppo.md.
system: ../../configs/sim.yaml

environment:
  observation: [delta_rad, pitch_step_rad, pitch_rad, integral_rad_s]
  integral_limit_rad_s: 1.0      # I = Σ Δ·T clamped to ±1 rad·s (anti-windup; 0.5 vs 1.0: docs/ppo.md)
  period_ms: 100
  episode_s: 80
  reference: paper_80s
  action_bounds: [-1, 1]
  action_scale_v: 24
  imbalance_range: [-0.15, 0.15]  # rad/s² per episode: the beam rests at up to ±10.5° at 0 V
  reward:
    abs_error: 1
    overshoot: 1          # per rad beyond the reference in the direction of the last step
    action_change: 0.02   # per action unit of |a_t − a_{t−1}| (0.02 ≈ 1.2°-equivalent for a full 24 V swing)

ppo:
  n_envs: 8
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
