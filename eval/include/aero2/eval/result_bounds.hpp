// The physical limit (tracking_limit.hpp) for what the evaluation reports: the 80-s profile's mean |θ − r|
// and the 10–90 % rise time of each paper step from rest at 0°, for a given plant and voltage clamp. Computed
// afresh from the configuration every time a report is made (a few milliseconds), never stored: a changed
// model, voltage or profile cannot leave a stale bound beside the results.
//
// Not real-time safe (allocates).
#pragma once

#include <string>
#include <vector>

#include "aero2/sim/plant_model.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::eval {

struct ResultBounds {
  bool valid = false;  // false: the limit could not be computed (error says why); reports show "n/a"
  std::string error;
  double voltage_limit = 0.0;               // the |u| bound used
  double profile_mean_abs_error_deg = 0.0;  // the 80-s run's floor
  std::vector<double> step_rise_time_s;     // indexed like rt::paper_step_targets_deg()
  double mean_step_rise_time_s = 0.0;
};

// The bound on `plant` with |u| ≤ min(voltage_limit, plant.voltage_limit).
ResultBounds result_bounds(const sim::PlantParams& plant, double voltage_limit);
// The bound for the configured simulated plant and loop.voltage_limit (the safety clamp).
ResultBounds result_bounds(const config::SystemConfig& config);

// value / bound (NaN when either is not a positive finite number).
double limit_ratio(double value, double bound);

}  // namespace aero2::eval
