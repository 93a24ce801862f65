#include "aero2/eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace aero2::eval {

double mean(std::span<const double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

double stddev(std::span<const double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  const double m = mean(v);
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size()));
}

double mean_abs_error(std::span<const double> y, std::span<const double> r) {
  if (y.size() != r.size()) throw std::invalid_argument("mean_abs_error: signals differ in length");
  if (y.empty()) return std::numeric_limits<double>::quiet_NaN();
  double s = 0.0;
  for (std::size_t i = 0; i < y.size(); ++i) s += std::abs(y[i] - r[i]);
  return s / static_cast<double>(y.size());
}

StepMetrics step_metrics(std::span<const double> t, std::span<const double> y, std::span<const double> u,
                         double target, double step_time, double settle_window_s) {
  if (t.size() != y.size() || t.size() != u.size())
    throw std::invalid_argument("step_metrics: signals differ in length");
  if (t.empty()) throw std::invalid_argument("step_metrics: empty signals");
  StepMetrics m;
  m.target = target;
  const double t_end = t.back();
  std::vector<double> y_win;
  std::vector<double> u_win;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t[i] >= t_end - settle_window_s) {
      y_win.push_back(y[i]);
      u_win.push_back(u[i]);
    }
  }
  m.y_final = mean(y_win);
  m.steady_state_error = target - m.y_final;
  m.steady_voltage_std = stddev(u_win);

  // Overshoot: the extreme beyond y∞ in the direction of the step, after the step.
  const double dir = target >= 0.0 ? 1.0 : -1.0;
  double peak = 0.0;
  bool have_peak = false;
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t[i] < step_time) continue;
    if (!have_peak || dir * y[i] > dir * peak) {
      peak = y[i];
      have_peak = true;
    }
  }
  m.overshoot_pct = 0.0;
  if (have_peak && std::abs(m.y_final) > 0.0 && dir * (peak - m.y_final) > 0.0) {
    m.overshoot_pct = (peak - m.y_final) / m.y_final * 100.0;
  }

  // Rise time between the first crossings of 10 % and 90 % of y∞.
  const double lo = 0.1 * m.y_final;
  const double hi = 0.9 * m.y_final;
  const double fdir = m.y_final >= 0.0 ? 1.0 : -1.0;
  double t10 = std::numeric_limits<double>::quiet_NaN();
  double t90 = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < t.size(); ++i) {
    if (t[i] < step_time) continue;
    if (std::isnan(t10) && fdir * y[i] >= fdir * lo) t10 = t[i];
    if (std::isnan(t90) && fdir * y[i] >= fdir * hi) {
      t90 = t[i];
      break;
    }
  }
  m.rise_time_s = t90 - t10;
  return m;
}

Percentiles percentiles(std::vector<double> values) {
  Percentiles p;
  p.count = values.size();
  if (values.empty()) return p;
  std::sort(values.begin(), values.end());
  auto rank = [&](double q) {
    const auto idx = static_cast<std::size_t>(std::ceil(q * static_cast<double>(values.size())));
    return values[std::clamp<std::size_t>(idx, 1, values.size()) - 1];
  };
  p.p50 = rank(0.50);
  p.p99 = rank(0.99);
  p.max = values.back();
  double s = 0.0;
  for (double v : values) s += v;
  p.mean = s / static_cast<double>(values.size());
  return p;
}

}  // namespace aero2::eval
