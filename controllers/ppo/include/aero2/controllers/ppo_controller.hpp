// PPO (paper §III-C): a frozen policy run in the loop at its own period (100 ms); the loop holds the voltage
// in between (zero-order hold).
//
//   observation = the layout recorded in the policy file (paper: Δ = θ − r, θ_t − θ_{t−1} over one period,
//   θ), u = action_scale_v · clip(mean(observation), action_low, action_high)        (deterministic action)
//
// The measured (quantised) pitch is observed, as on the bench. reset() restarts the pitch difference at the
// current pitch (bumpless: no spurious step); a policy with the integral term also gets the integral that
// reproduces the applied voltage where the policy allows it (bounded bisection).
//
// Configuration (controllers.ppo):
//   policy: FILE           safetensors policy, relative to the config file (required)
//   period_ms: 100         must equal the policy's metadata period
//   allow_clamping: false  whether a policy whose voltage range exceeds loop.voltage_limit may run clamped
//
// Construction and parsing load and validate the file (not real-time safe); reset()/update() are real-time
// safe: no allocation, the forward pass uses buffers allocated at construction.
#pragma once

#include <limits>
#include <memory>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/controllers/ppo_observation.hpp"
#include "aero2/controllers/ppo_policy.hpp"

namespace aero2::ctl {

struct PpoParams {
  std::filesystem::path policy_file;
  std::shared_ptr<const PpoPolicy> policy;  // loaded once at configuration; shared by every instance
  double period_s = 0.1;
  // The policy file could not be found or loaded: the error at its key (file:line:column: key: why). The
  // controller counts as configured, and building it throws this (aero2d and `--controller all` stop on it);
  // a program that runs another controller does not need the file.
  std::string load_error;
};

// Loads the policy named by `policy:`; a missing or bad file is kept as load_error (the section's other
// keys are still checked). A missing `controllers.ppo` section leaves the controller unconfigured
// (make_controller then says so).
PpoParams parse_ppo(const config::ConfigNode& node, const LoopFacts& facts);

class PpoController final : public Controller {
 public:
  // Throws std::invalid_argument without a policy.
  explicit PpoController(const PpoParams& params);

  std::string_view name() const noexcept override { return "ppo"; }
  double period_s() const noexcept override { return params_.period_s; }
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  // Remembers the measured pitch at the controller's own period, so that the first observation after a
  // switch has the pitch step over one whole period, as in training.
  void track(const ControlInput& input) noexcept override;
  // Only a policy with the integral term can reproduce the applied voltage at a switch.
  bool bumpless() const noexcept override { return builder_.has_integral(); }

  const PpoPolicy& policy() const { return *params_.policy; }
  // The last observation given to the policy (tests, telemetry).
  std::span<const double> last_observation() const { return observation_; }

 private:
  double evaluate(std::span<const double> obs) noexcept;

  PpoParams params_;
  PpoObservation builder_;
  std::vector<double> observation_;
  std::vector<double> workspace_;
  // Tracking: the pitch at the last two period-spaced grid points (times NaN: not tracking).
  double track_time_ = std::numeric_limits<double>::quiet_NaN();
  double grid_time_[2] = {0.0, 0.0};
  double grid_pitch_[2] = {0.0, 0.0};
};

}  // namespace aero2::ctl
