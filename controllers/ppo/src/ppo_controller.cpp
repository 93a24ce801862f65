#include "aero2/controllers/ppo_controller.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace aero2::ctl {

PpoParams parse_ppo(const config::ConfigNode& node, const LoopFacts& facts) {
  const double voltage_limit = facts.voltage_limit;
  PpoParams p;
  try {
    p.policy_file = node.file("policy", true);
    try {
      p.policy = std::make_shared<const PpoPolicy>(PpoPolicy::load(p.policy_file));
    } catch (const std::exception& e) {  // PolicyError, SafetensorsError, bad_alloc on an absurd file
      node.fail("policy", e.what());
    }
  } catch (const config::ConfigError& e) {
    // Deferred to whoever builds the controller: a copied configuration whose policy path no longer
    // resolves still runs `aero2-eval --controller lqi`, and a misspelt key further down is still reported
    // (issue 25 item 5). The section's other keys are read so that the strict check knows them.
    p.load_error = e.what();
    (void)node.number_in("period_ms", 100.0, 0.1, 10000.0);
    (void)node.boolean("allow_clamping", false);
    return p;
  }
  const auto& m = p.policy->metadata();
  p.period_s = node.number_in("period_ms", m.period_s * 1e3, 0.1, 10000.0) * 1e-3;
  if (std::abs(p.period_s - m.period_s) > 1e-9 * m.period_s) {
    char buf[160];
    std::snprintf(buf, sizeof buf,
                  "%.6g ms differs from the policy's period %.6g ms (it was trained at that rate)",
                  p.period_s * 1e3, m.period_s * 1e3);
    node.fail("period_ms", buf);
  }
  const bool allow_clamping = node.boolean("allow_clamping", false);
  const double v_max = m.action_scale_v * std::max(std::abs(m.action_low), std::abs(m.action_high));
  if (v_max > voltage_limit * (1.0 + 1e-12) && !allow_clamping) {
    char buf[200];
    std::snprintf(
        buf, sizeof buf,
        "the policy commands up to %.4g V but loop.voltage_limit is %.4g V; set allow_clamping: true "
        "to run it clamped",
        v_max, voltage_limit);
    node.fail("policy", buf);
  }
  return p;
}

PpoController::PpoController(const PpoParams& params)
    : params_(params),
      builder_(params.policy ? std::span<const ObservationTerm>(params.policy->metadata().observation)
                             : std::span<const ObservationTerm>(paper_observation()),
               params.period_s, params.policy ? params.policy->metadata().integral_limit_rad_s : 0.0) {
  if (!params_.policy) throw std::invalid_argument("ppo: no policy loaded");
  observation_.assign(params_.policy->observation_size(), 0.0);
  workspace_.assign(params_.policy->workspace_size(), 0.0);
}

double PpoController::evaluate(std::span<const double> obs) noexcept {
  return params_.policy->voltage(obs, workspace_);
}

void PpoController::track(const ControlInput& input) noexcept {
  const double since = input.time_s - track_time_;
  if (!(std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s)) {
    grid_time_[0] = grid_time_[1] = input.time_s;
    grid_pitch_[0] = grid_pitch_[1] = input.pitch_rad;
  } else if (input.time_s - grid_time_[1] >= params_.period_s * (1.0 - 1e-6)) {
    grid_time_[0] = grid_time_[1];
    grid_pitch_[0] = grid_pitch_[1];
    grid_time_[1] = input.time_s;
    grid_pitch_[1] = input.pitch_rad;
  }
  track_time_ = input.time_s;
}

void PpoController::reset(const ControlInput& input) noexcept {
  // The pitch one period ago: interpolated between the tracked grid points (the plant is smooth over a
  // period), or the current pitch (a zero step) when there is no tracked history.
  double previous = input.pitch_rad;
  const double since = input.time_s - track_time_;
  if (std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s) {
    const double when = input.time_s - params_.period_s;
    const double span = grid_time_[1] - grid_time_[0];
    if (span > 0.0) {
      const double f = std::clamp((when - grid_time_[0]) / span, 0.0, 1.0);
      previous = grid_pitch_[0] + f * (grid_pitch_[1] - grid_pitch_[0]);
    } else {
      previous = grid_pitch_[1];
    }
  }
  track_time_ = std::numeric_limits<double>::quiet_NaN();
  builder_.reset(previous);
  if (!builder_.has_integral()) return;
  // Bumpless start: the integral I for which the first update reproduces the applied voltage, by bisection
  // over [−limit, limit] (the policy is assumed monotonic in I there; otherwise the better end is kept).
  const double limit = builder_.integral_limit();
  auto output = [&](double integral) {
    builder_.peek(input.pitch_rad, input.reference_rad, integral, observation_);
    return evaluate(observation_) - input.applied_voltage;
  };
  double lo = -limit;
  double hi = limit;
  double f_lo = output(lo);
  const double f_hi = output(hi);
  if (!std::isfinite(f_lo) || !std::isfinite(f_hi)) return;
  if ((f_lo > 0.0) == (f_hi > 0.0)) {
    builder_.reset(previous, std::abs(f_lo) < std::abs(f_hi) ? lo : hi);
    return;
  }
  for (int i = 0; i < 40; ++i) {
    const double mid = 0.5 * (lo + hi);
    const double f_mid = output(mid);
    if ((f_mid > 0.0) == (f_lo > 0.0)) {
      lo = mid;
      f_lo = f_mid;
    } else {
      hi = mid;
    }
  }
  builder_.reset(previous, 0.5 * (lo + hi));
}

ControlOutput PpoController::update(const ControlInput& input) noexcept {
  track_time_ = std::numeric_limits<double>::quiet_NaN();
  builder_.observe(input.pitch_rad, input.reference_rad, observation_);
  const double u = evaluate(observation_);
  if (!std::isfinite(u)) return ControlOutput{0.0, UpdateStatus::fault};
  return ControlOutput{u, UpdateStatus::ok};
}

}  // namespace aero2::ctl
