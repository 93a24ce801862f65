#include "aero2/eval/result_bounds.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "aero2/eval/tracking_limit.hpp"
#include "aero2/rt/reference_profile.hpp"

namespace aero2::eval {

namespace {
constexpr double kRadToDeg = 180.0 / std::numbers::pi;
}

ResultBounds result_bounds(const sim::PlantParams& plant, double voltage_limit) {
  ResultBounds b;
  try {
    const TrackingLimit profile = tracking_limit(plant, voltage_limit, rt::ReferenceProfile::paper_80s());
    b.profile_mean_abs_error_deg = profile.mean_abs_error_rad * kRadToDeg;
    double sum = 0.0;
    for (double target_deg : rt::paper_step_targets_deg()) {
      const TransitionBound t = time_optimal_transition(plant, voltage_limit, 0.0, target_deg / kRadToDeg);
      b.step_rise_time_s.push_back(t.rise_time_s);
      sum += t.rise_time_s;
    }
    b.mean_step_rise_time_s = sum / static_cast<double>(b.step_rise_time_s.size());
    b.voltage_limit = std::min(voltage_limit, plant.voltage_limit);
    b.valid = true;
  } catch (const std::invalid_argument& e) {
    b = ResultBounds{};
    b.error = e.what();
  }
  return b;
}

ResultBounds result_bounds(const config::SystemConfig& config) {
  return result_bounds(config.sim.plant, config.loop.voltage_limit);
}

double limit_ratio(double value, double bound) {
  if (!std::isfinite(value) || !std::isfinite(bound) || !(bound > 0.0))
    return std::numeric_limits<double>::quiet_NaN();
  return value / bound;
}

}  // namespace aero2::eval
