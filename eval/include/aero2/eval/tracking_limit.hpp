// The physical limit of reference tracking on the configured plant: how small the 80-s run's mean |θ − r| and
// each step's 10–90 % rise time can be for any causal controller (no preview of the reference) whose voltage
// stays within the limit.
//
// Method (docs/limit.md): at each set-point change the beam is at rest at the old set-point. The fastest way
// to the new one is time-optimal control, which for this pendulum over transitions much shorter than its
// period (≈ 7 s) is bang-bang with one switch: full voltage towards the target, then full voltage against it
// until the rate reaches zero exactly at the target, where the steady-state voltage holds it. The switch time
// is found by bisection on the nonlinear model (the simulated plant's own right-hand side: gravity, damping,
// imbalance, thrust dead-zone, saturation), integrated with RK4 at a fine fixed step; the error integral
// ∫|θ − r| dt of each transition is summed over the profile. Measurement effects (quantisation, noise) are
// not part of the bound: it is what the mechanics allow.
//
// Not real-time safe (allocates); a few milliseconds for the paper's profile.
#pragma once

#include <vector>

#include "aero2/rt/reference_profile.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::eval {

struct TransitionBound {
  double from_rad = 0.0;
  double to_rad = 0.0;
  double switch_time_s = 0.0;  // full voltage towards the target until here, then full voltage against it
  double duration_s = 0.0;     // arrival at rest at the target
  double abs_error_integral_rad_s = 0.0;  // ∫ |θ − to| dt over the transition
  double rise_time_s = 0.0;               // 10 % to 90 % of the change
  double peak_rate_rad_s = 0.0;
};

struct TrackingLimit {
  std::vector<TransitionBound> transitions;  // one per set-point change of the profile
  double duration_s = 0.0;                   // the profile's length
  double mean_abs_error_rad = 0.0;           // Σ error integrals / duration
};

struct LimitOptions {
  double step_s = 1e-4;  // RK4 step of the bound's integration
};

// The time-optimal transition from rest at from_rad to rest at to_rad with |u| ≤ voltage_limit on the plant's
// model. Throws std::invalid_argument when the target cannot be held (steady-state voltage beyond the limit)
// or the braking phase cannot stop the beam.
TransitionBound time_optimal_transition(const sim::PlantParams& plant, double voltage_limit, double from_rad,
                                        double to_rad, const LimitOptions& options = {});

// The bound for a whole piecewise-constant profile, starting at rest at its first value. Each segment must be
// long enough for the transition into it to finish (otherwise std::invalid_argument names the segment).
TrackingLimit tracking_limit(const sim::PlantParams& plant, double voltage_limit,
                             const rt::ReferenceProfile& profile, const LimitOptions& options = {});

}  // namespace aero2::eval
