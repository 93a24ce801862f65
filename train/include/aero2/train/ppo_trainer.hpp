// PPO as Stable-Baselines3 runs it (stable_baselines3/ppo/ppo.py; docs/ppo.md), on vectorised PitchEnvs, in
// float like PyTorch.
//
// One iteration = a rollout of n_steps in each of n_envs environments, then n_epochs passes over the
// shuffled rollout in minibatches. Work is split so the result does not depend on the thread count:
//   rollout — worker w steps a fixed contiguous block of environments; each environment samples its actions
//             from its own random stream and evaluates the networks sample by sample;
//   update  — per minibatch, the actor's gradient (worker 0) and the critic's (worker 1) are computed at the
//             same time; they meet once to form the global gradient norm, then each applies Adam to its own
//             parameters. With one thread the same arithmetic runs in sequence.
// So for a seed the trained policy is byte-identical for any thread count (tests check 1 vs 2 threads).
//
// Not real-time code.
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "aero2/controllers/ppo_policy.hpp"
#include "aero2/controllers/safetensors.hpp"
#include "aero2/train/mlp.hpp"
#include "aero2/train/pitch_env.hpp"
#include "aero2/train/train_config.hpp"
#include "aero2/train/worker_pool.hpp"

namespace aero2::train {

struct IterationStats {
  std::uint64_t steps = 0;                  // environment steps so far
  double wall_s = 0.0;                      // training wall time so far (excludes evaluation, checkpoints)
  double rollout_s = 0.0;                   // this iteration: collecting the rollout
  double update_s = 0.0;                    // this iteration: the PPO update
  std::size_t chunks = 0;                   // minibatch chunks of the update ...
  std::size_t parallel_chunks = 0;          // ... of which ran actor ∥ critic on two threads
  double mean_episode_reward = 0.0;         // over the last 100 finished episodes (SB3's ep_rew_mean)
  double mean_episode_abs_error_deg = 0.0;  // mean |Δ| of the same episodes, in degrees (the paper's metric)
  std::size_t episodes = 0;                 // finished episodes so far
  double policy_loss = 0.0;
  double value_loss = 0.0;
  double entropy_loss = 0.0;
  double approx_kl = 0.0;
  double clip_fraction = 0.0;
  double explained_variance = 0.0;
  double action_std = 0.0;
  double eval_abs_error_deg = -1.0;  // deterministic episode, when evaluated this iteration (else < 0)
};

class PpoTrainer {
 public:
  PpoTrainer(const TrainConfig& config, std::uint64_t seed, unsigned threads);

  std::uint64_t steps() const { return steps_; }
  std::size_t steps_per_iteration() const { return config_.ppo.n_steps * config_.ppo.n_envs; }
  const TrainConfig& config() const { return config_; }
  std::uint64_t seed() const { return seed_; }

  // One rollout and one update.
  IterationStats iterate();
  // Scheduling of the update's minibatches: 0 = measured choice (default), 1 = one thread, 2 = actor ∥
  // critic. Results are the same bytes in every mode (tests check it); this only moves work between threads.
  void set_update_mode(int mode) { forced_mode_ = mode; }
  // The actor's mean for one observation (the trainer's own float arithmetic).
  double actor_mean(std::span<const float> obs) const;
  // Mean |Δ| in degrees of one deterministic episode (clip(mean)) on a fresh environment.
  double evaluate_deterministic() const;

  const std::vector<IterationStats>& history() const { return history_; }
  void record_evaluation(double abs_error_deg) { history_.back().eval_abs_error_deg = abs_error_deg; }

  // The SB3-named state dict (actor, log_std, critic) and the metadata the runtime needs.
  std::vector<ctl::TensorToWrite> policy_tensors() const;
  ctl::PolicyMetadata policy_metadata() const;
  void export_policy(const std::filesystem::path& path,
                     const std::map<std::string, std::string>& extra) const;

  // A checkpoint holds everything that evolves (networks, Adam, random streams, environments, statistics),
  // so a resumed run continues exactly as the uninterrupted one. load_checkpoint refuses a checkpoint of a
  // different configuration or seed.
  void save_checkpoint(const std::filesystem::path& path) const;
  void load_checkpoint(const std::filesystem::path& path);

  // For tests: the flat parameter vector [actor | log_std | critic] and the networks. Code outside
  // aero2_train must not instantiate Mlp<float>'s methods: aero2_train is built for x86-64-v3, and a second,
  // baseline instantiation in another translation unit would replace some of its calls at link time (ODR),
  // so results would depend on inlining. Use actor_mean() instead.
  const AlignedVector<float>& parameters() const { return params_; }
  const Mlp<float>& actor() const { return actor_; }
  const Mlp<float>& critic() const { return critic_; }
  std::size_t log_std_offset() const { return log_std_offset_; }
  std::size_t critic_offset() const { return critic_offset_; }

 private:
  void collect_rollout();
  void update(IterationStats& stats);
  std::string fingerprint() const;

  TrainConfig config_;
  std::uint64_t seed_;
  std::unique_ptr<WorkerPool> pool_;
  Mlp<float> actor_;
  Mlp<float> critic_;
  std::size_t log_std_offset_ = 0;
  std::size_t critic_offset_ = 0;
  AlignedVector<float> params_, grads_, adam_m_, adam_v_;
  std::uint64_t adam_step_ = 0;
  Rng shuffle_rng_;
  std::vector<Rng> action_rngs_;
  std::vector<PitchEnv> envs_;
  std::size_t obs_dim_ = 0;

  // Rollout buffer, env-major (index e·n_steps + t); observations column-major [obs_dim × N].
  std::vector<float> buf_obs_, buf_actions_, buf_values_, buf_log_probs_, buf_advantages_, buf_returns_;
  std::vector<float> buf_rewards_;
  std::vector<std::uint8_t> buf_episode_starts_;
  AlignedVector<float> last_obs_;  // [obs_dim × n_envs]
  std::vector<std::uint8_t> last_dones_;
  std::vector<float> last_values_;
  std::vector<double> episode_reward_, episode_abs_error_;  // running sums of the current episodes

  std::deque<std::array<double, 2>> recent_;  // last 100 episodes: (reward, mean |Δ| deg)
  std::size_t episodes_ = 0;
  std::uint64_t steps_ = 0;
  double wall_s_ = 0.0;
  std::vector<IterationStats> history_;
  // Scheduling only (never affects results): measured µs per minibatch on one and on two threads.
  std::array<double, 2> mode_us_{0.0, 0.0};
  std::uint64_t chunks_run_ = 0;
  int forced_mode_ = 0;
};

}  // namespace aero2::train
