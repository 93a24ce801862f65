// A frozen PPO policy: Stable-Baselines3's actor (MLP with tanh or ReLU hidden layers, linear action head,
// state-independent log std) loaded from a safetensors file whose tensors are named as SB3's
// `policy.state_dict()` (Stable-Baselines3's ActorCriticPolicy; names in docs/ppo.md), so an SB3 policy is
// exported with
//
//   safetensors.torch.save_file(model.policy.state_dict(), "p.safetensors", metadata={
//       "format": "aero2-ppo-policy-1", "observation": "delta_rad,pitch_step_rad,pitch_rad",
//       "period_s": "0.1", "action_low": "-1", "action_high": "1", "action_scale_v": "24",
//       "activation": "tanh", "trained_on": "..."})
//
// or, from an SB3 .zip, with scripts/aero2-import-sb3 (docs/ppo.md), which reads all of that from the zip.
//
// Tensors: log_std [1]; mlp_extractor.policy_net.{0,2,4..}.weight [h, in] / .bias [h]; action_net.weight
// [1, h] / .bias [1]; optionally the critic (mlp_extractor.value_net.*, value_net.*), validated but unused.
// Any other tensor, a wrong shape or dtype, a non-finite value or a missing/invalid metadata entry refuses
// the file with a PolicyError that says which.
//
// Metadata (strings): format = aero2-ppo-policy-1; observation = comma-separated terms (ppo_observation.hpp);
// period_s; action_low < action_high (the policy's action bounds); action_scale_v (volts per action unit);
// integral_limit_rad_s (required with the integral term); activation (required: "tanh" or "relu", SB3's
// policy_kwargs.activation_fn — it is not in the state dict, so a file without it is refused rather than
// assumed); every other entry (trained_on, command, seed, ...) is kept as information.
//
// Loading is not real-time safe; mean_action()/voltage() with a caller-provided workspace are.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

#include "aero2/controllers/ppo_observation.hpp"
#include "aero2/controllers/safetensors.hpp"

namespace aero2::ctl {

class PolicyError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr const char* kPolicyFormat = "aero2-ppo-policy-1";

// The hidden layers' activation (torch.nn.Tanh / torch.nn.ReLU).
enum class Activation : std::uint8_t { tanh, relu };
const char* to_string(Activation a) noexcept;

struct PolicyMetadata {
  std::vector<ObservationTerm> observation;
  double period_s = 0.1;
  double action_low = -1.0;
  double action_high = 1.0;
  double action_scale_v = 24.0;
  double integral_limit_rad_s = 0.0;           // 0 without the integral term
  Activation activation = Activation::tanh;    // what aero2-train trains; files must say it
  std::map<std::string, std::string> entries;  // the whole __metadata__ as read (or to be written)
};

// Validates and interprets __metadata__. Throws PolicyError.
PolicyMetadata parse_policy_metadata(const std::map<std::string, std::string>& entries);
// The entries to write for a policy: `extra` (trained_on, command, ...) plus the required keys.
std::map<std::string, std::string> policy_metadata_entries(const PolicyMetadata& m,
                                                           const std::map<std::string, std::string>& extra);

// y = W·x + b with W [out, in] row-major, as PyTorch's nn.Linear and safetensors store it.
struct DenseLayer {
  std::size_t in = 0;
  std::size_t out = 0;
  std::vector<double> weight;
  std::vector<double> bias;
};

// Bounds that keep one update well inside its real-time budget and refuse absurd files.
inline constexpr std::size_t kMaxHiddenLayers = 4;
inline constexpr std::size_t kMaxLayerWidth = 256;

class PpoPolicy {
 public:
  // Throws PolicyError (or SafetensorsError for a malformed file), the message naming the file.
  static PpoPolicy load(const std::filesystem::path& path);
  static PpoPolicy from_safetensors(const SafetensorsFile& file);

  const PolicyMetadata& metadata() const { return metadata_; }
  std::size_t observation_size() const { return metadata_.observation.size(); }
  const std::vector<DenseLayer>& actor_hidden() const { return hidden_; }
  const DenseLayer& action_head() const { return head_; }
  double log_std() const { return log_std_; }
  bool has_critic() const { return has_critic_; }
  // Doubles the caller must provide to mean_action().
  std::size_t workspace_size() const { return 2 * max_width_; }

  // The Gaussian's mean for one observation (obs.size() == observation_size()). Real-time safe.
  double mean_action(std::span<const double> obs, std::span<double> workspace) const noexcept;
  // Deterministic action clip(mean, low, high) times the scale, in volts. Real-time safe.
  double voltage(std::span<const double> obs, std::span<double> workspace) const noexcept;

 private:
  PolicyMetadata metadata_;
  std::vector<DenseLayer> hidden_;
  DenseLayer head_;
  double log_std_ = 0.0;
  bool has_critic_ = false;
  std::size_t max_width_ = 1;
};

}  // namespace aero2::ctl
