// The pieces of Stable-Baselines3's PPO (stable_baselines3/ppo/ppo.py; docs/ppo.md) as plain functions, so
// each is tested on its own: the diagonal Gaussian, GAE with the time-limit bootstrap, the clipped surrogate
// and value losses with their gradients, per-minibatch advantage normalisation, global gradient-norm clipping
// and PyTorch's Adam. All real-time safe in the sense of allocation-free (they write into caller buffers).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <numbers>
#include <span>

namespace aero2::train {

// log N(a; μ, σ²) for one action dimension, σ = exp(log_std).
inline double gaussian_log_prob(double a, double mean, double log_std) {
  const double z = (a - mean) * std::exp(-log_std);
  return -0.5 * z * z - log_std - 0.5 * std::log(2.0 * std::numbers::pi);
}
// Differential entropy of N(μ, σ²): ½ + ½·log(2π) + log σ.
inline double gaussian_entropy(double log_std) {
  return 0.5 + 0.5 * std::log(2.0 * std::numbers::pi) + log_std;
}

// GAE(γ, λ) over a rollout stored env-major: index e·n_steps + t. episode_starts[i] = 1 when step i is the
// first of an episode (SB3's episode_starts); last_values/last_dones describe the observation after the final
// step. Time-limit ends are handled before this call by adding γ·V(terminal observation) to the reward, as
// SB3 does. Writes advantages and returns = advantages + values.
template <class V>
void compute_gae(std::span<const V> rewards, std::span<const V> values,
                 std::span<const std::uint8_t> episode_starts, std::span<const V> last_values,
                 std::span<const std::uint8_t> last_dones, std::size_t n_steps, std::size_t n_envs,
                 double gamma, double lambda, std::span<V> advantages, std::span<V> returns) {
  for (std::size_t e = 0; e < n_envs; ++e) {
    double gae = 0.0;
    for (std::size_t t = n_steps; t-- > 0;) {
      const std::size_t i = e * n_steps + t;
      double next_non_terminal = 0.0;
      double next_value = 0.0;
      if (t == n_steps - 1) {
        next_non_terminal = 1.0 - static_cast<double>(last_dones[e]);
        next_value = static_cast<double>(last_values[e]);
      } else {
        next_non_terminal = 1.0 - static_cast<double>(episode_starts[i + 1]);
        next_value = static_cast<double>(values[i + 1]);
      }
      const double delta = static_cast<double>(rewards[i]) + gamma * next_value * next_non_terminal -
                           static_cast<double>(values[i]);
      gae = delta + gamma * lambda * next_non_terminal * gae;
      advantages[i] = static_cast<V>(gae);
      returns[i] = static_cast<V>(gae + static_cast<double>(values[i]));
    }
  }
}

// (adv − mean)/(std + 1e-8) with the unbiased std (torch.std), in place; a single sample is left unchanged
// (SB3 only normalises when the minibatch has more than one sample).
template <class S>
void normalise_advantages(std::span<S> adv) {
  const std::size_t n = adv.size();
  if (n < 2) return;
  double mean = 0.0;
  for (const S a : adv) mean += static_cast<double>(a);
  mean /= static_cast<double>(n);
  double var = 0.0;
  for (const S a : adv) var += (static_cast<double>(a) - mean) * (static_cast<double>(a) - mean);
  const double sd = std::sqrt(var / static_cast<double>(n - 1));
  for (S& a : adv) a = static_cast<S>((static_cast<double>(a) - mean) / (sd + 1e-8));
}

struct ActorLoss {
  double policy_loss = 0.0;   // −mean(min(A·ρ, A·clip(ρ)))
  double entropy_loss = 0.0;  // −mean(entropy)
  double approx_kl = 0.0;     // mean((ρ − 1) − log ρ), SB3's estimator
  double clip_fraction = 0.0;
};

// The clipped surrogate plus ent_coef·entropy_loss for a minibatch, and its gradient with respect to each
// sample's mean (d_mean) and to log_std (d_log_std). adv must already be normalised.
template <class S>
ActorLoss actor_loss(std::span<const S> mean, std::span<const S> actions, std::span<const S> old_log_prob,
                     std::span<const S> adv, double log_std, double clip_range, double ent_coef,
                     std::span<S> d_mean, double& d_log_std) {
  const std::size_t n = mean.size();
  const double inv_n = 1.0 / static_cast<double>(n);
  const double inv_var = std::exp(-2.0 * log_std);
  ActorLoss out;
  double g_log_std = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double diff = static_cast<double>(actions[i]) - static_cast<double>(mean[i]);
    const double logp =
        gaussian_log_prob(static_cast<double>(actions[i]), static_cast<double>(mean[i]), log_std);
    const double log_ratio = logp - static_cast<double>(old_log_prob[i]);
    const double ratio = std::exp(log_ratio);
    const double a = static_cast<double>(adv[i]);
    const double clipped = std::clamp(ratio, 1.0 - clip_range, 1.0 + clip_range);
    const double s1 = a * ratio;
    const double s2 = a * clipped;
    out.policy_loss -= std::min(s1, s2) * inv_n;
    out.approx_kl += ((ratio - 1.0) - log_ratio) * inv_n;
    if (std::abs(ratio - 1.0) > clip_range) out.clip_fraction += inv_n;
    // d(−min)/dρ: through the unclipped term when it is the smaller one, else through clip (0 outside range).
    double d_ratio = 0.0;
    if (s1 <= s2 || (ratio > 1.0 - clip_range && ratio < 1.0 + clip_range)) d_ratio = -a * inv_n;
    const double d_logp = d_ratio * ratio;
    d_mean[i] = static_cast<S>(d_logp * diff * inv_var);  // ∂logp/∂μ = (a − μ)/σ²
    g_log_std += d_logp * (diff * diff * inv_var - 1.0);  // ∂logp/∂logσ = (a − μ)²/σ² − 1
  }
  out.entropy_loss = -gaussian_entropy(log_std);
  g_log_std += ent_coef * -1.0;  // ∂(−entropy)/∂logσ = −1
  d_log_std = g_log_std;
  return out;
}

// vf_coef·mean((R − V)²) and its gradient with respect to each value; returns the plain MSE.
template <class S>
double value_loss(std::span<const S> values, std::span<const S> returns, double vf_coef,
                  std::span<S> d_values) {
  const std::size_t n = values.size();
  const double inv_n = 1.0 / static_cast<double>(n);
  double mse = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double d = static_cast<double>(values[i]) - static_cast<double>(returns[i]);
    mse += d * d * inv_n;
    d_values[i] = static_cast<S>(vf_coef * 2.0 * d * inv_n);
  }
  return mse;
}

// torch.nn.utils.clip_grad_norm_: the factor min(1, max_norm/(‖g‖ + 1e-6)) for one global L2 norm.
inline double clip_coefficient(double total_norm, double max_norm) {
  return std::min(1.0, max_norm / (total_norm + 1e-6));
}

template <class S>
double squared_norm(std::span<const S> g) {
  double s = 0.0;
  for (const S v : g) s += static_cast<double>(v) * static_cast<double>(v);
  return s;
}

struct AdamSettings {
  double lr = 3e-4;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-5;  // SB3's PPO passes eps=1e-5 to torch.optim.Adam
};

// One torch.optim.Adam step (no weight decay, no amsgrad) on a slice of the parameters; `step` is the step
// number after increment (1 for the first step). The gradient is multiplied by grad_scale first (clipping).
template <class S>
void adam_step(std::span<S> params, std::span<const S> grads, std::span<S> m, std::span<S> v,
               std::uint64_t step, const AdamSettings& s, double grad_scale) {
  const double bc1 = 1.0 - std::pow(s.beta1, static_cast<double>(step));
  const double bc2 = 1.0 - std::pow(s.beta2, static_cast<double>(step));
  const double step_size = s.lr / bc1;
  const double bc2_sqrt = std::sqrt(bc2);
  // Element loop in S only, so the compiler vectorises it (sqrtps for float).
  const S b1 = static_cast<S>(s.beta1);
  const S b2 = static_cast<S>(s.beta2);
  const S one = S(1);
  const S scale = static_cast<S>(grad_scale);
  const S inv_bc2_sqrt = static_cast<S>(1.0 / bc2_sqrt);
  const S eps = static_cast<S>(s.eps);
  const S lr = static_cast<S>(step_size);
  S* __restrict p = params.data();
  const S* __restrict gr = grads.data();
  S* __restrict mm = m.data();
  S* __restrict vv = v.data();
  const std::size_t n = params.size();
  for (std::size_t i = 0; i < n; ++i) {
    const S g = gr[i] * scale;
    mm[i] = b1 * mm[i] + (one - b1) * g;
    vv[i] = b2 * vv[i] + (one - b2) * g * g;
    p[i] -= lr * mm[i] / (std::sqrt(vv[i]) * inv_bc2_sqrt + eps);
  }
}

}  // namespace aero2::train
