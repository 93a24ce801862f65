// The paper's evaluation metrics (§II-B), on plain signals so they can be tested on hand-built data.
#pragma once

#include <span>
#include <vector>

namespace aero2::eval {

// mean |y − r| over all samples, in the unit of the inputs.
double mean_abs_error(std::span<const double> y, std::span<const double> r);

struct StepMetrics {
  double target = 0.0;
  double y_final = 0.0;             // y∞: mean of y over the settling window
  double steady_state_error = 0.0;  // e∞ = r − y∞
  double overshoot_pct = 0.0;  // Mp = (y_peak − y∞)/y∞·100, y_peak the extreme in the step's direction
  double rise_time_s = 0.0;    // first 10 % crossing of y∞ to first 90 % crossing; NaN if never reached
  double steady_voltage_std = 0.0;  // std of u over the settling window
};

// t, y, u sampled together; the step happens at step_time (y starts from y(step_time) ≈ 0) to target.
// The settling window is the last settle_window_s of the record.
StepMetrics step_metrics(std::span<const double> t, std::span<const double> y, std::span<const double> u,
                         double target, double step_time, double settle_window_s = 5.0);

struct Percentiles {
  double p50 = 0.0;
  double p99 = 0.0;
  double max = 0.0;
  double mean = 0.0;
  std::size_t count = 0;
};

// Nearest-rank percentiles of the values (copied and sorted).
Percentiles percentiles(std::vector<double> values);

double mean(std::span<const double> v);
double stddev(std::span<const double> v);  // population standard deviation

}  // namespace aero2::eval
