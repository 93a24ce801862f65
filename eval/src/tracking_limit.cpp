#include "aero2/eval/tracking_limit.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "aero2/controllers/bracketed_root.hpp"

namespace aero2::eval {

namespace {

struct BeamState {
  double pitch = 0.0;
  double rate = 0.0;
};

// One RK4 step of the plant's own right-hand side at a constant effective (post dead-zone) voltage.
BeamState rk4(const sim::SimPlant& plant, BeamState x, double u_eff, double h) {
  const auto f = [&](double th, double om) { return plant.acceleration(th, om, u_eff); };
  const double k1t = x.rate;
  const double k1w = f(x.pitch, x.rate);
  const double k2t = x.rate + 0.5 * h * k1w;
  const double k2w = f(x.pitch + 0.5 * h * k1t, k2t);
  const double k3t = x.rate + 0.5 * h * k2w;
  const double k3w = f(x.pitch + 0.5 * h * k2t, k3t);
  const double k4t = x.rate + h * k3w;
  const double k4w = f(x.pitch + h * k3t, k4t);
  return {x.pitch + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t),
          x.rate + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)};
}

// Accumulates the error integral and the 10/90 % crossing times along a trajectory, one segment at a time
// (linear interpolation inside a segment).
struct TrajectoryMeasure {
  double from = 0.0;
  double to = 0.0;
  double error_integral = 0.0;
  double t10 = -1.0;
  double t90 = -1.0;
  double peak_rate = 0.0;

  void segment(double t0, const BeamState& a, double t1, const BeamState& b) {
    error_integral += 0.5 * (std::abs(a.pitch - to) + std::abs(b.pitch - to)) * (t1 - t0);
    peak_rate = std::max(peak_rate, std::abs(b.rate));
    crossing(t0, a.pitch, t1, b.pitch, 0.1, t10);
    crossing(t0, a.pitch, t1, b.pitch, 0.9, t90);
  }

  void crossing(double t0, double p0, double t1, double p1, double fraction, double& at) const {
    if (at >= 0.0) return;
    const double level = from + fraction * (to - from);
    const double s0 = (p0 - level) * (to - from);
    const double s1 = (p1 - level) * (to - from);
    if (s0 < 0.0 && s1 >= 0.0) at = t0 + (t1 - t0) * (-s0 / (s1 - s0));
  }
};

struct BangBangResult {
  double stop_pitch = 0.0;
  double stop_time = 0.0;
};

// Full voltage towards the target for switch_s, then against it until the rate returns to zero. With a
// measure, records the trajectory.
BangBangResult bang_bang(const sim::SimPlant& plant, double voltage, double from, double direction,
                         double switch_s, double h, TrajectoryMeasure* measure) {
  const double push = plant.thrust_voltage(direction * voltage);
  const double brake = plant.thrust_voltage(-direction * voltage);
  BeamState x{from, 0.0};
  double t = 0.0;
  while (t < switch_s) {
    const double step = std::min(h, switch_s - t);
    const BeamState next = rk4(plant, x, push, step);
    if (measure != nullptr) measure->segment(t, x, t + step, next);
    x = next;
    t += step;
  }
  // Braking: bounded by the time full braking needs to cancel the largest rate the push can build.
  const double limit_s = t + 100.0;
  while (t < limit_s) {
    const BeamState next = rk4(plant, x, brake, h);
    if (direction * next.rate <= 0.0) {
      // The rate crosses zero inside this step: stop there (linear interpolation of the crossing).
      const double f = x.rate / (x.rate - next.rate);
      const BeamState stop{x.pitch + f * (next.pitch - x.pitch), 0.0};
      if (measure != nullptr) measure->segment(t, x, t + f * h, stop);
      return {stop.pitch, t + f * h};
    }
    if (measure != nullptr) measure->segment(t, x, t + h, next);
    x = next;
    t += h;
  }
  throw std::invalid_argument("limit: the braking phase does not stop the beam");
}

}  // namespace

TransitionBound time_optimal_transition(const sim::PlantParams& params, double voltage_limit, double from_rad,
                                        double to_rad, const LimitOptions& options) {
  sim::PlantParams p = params;
  p.noise_std_rad = 0.0;
  p.voltage_limit = std::min(p.voltage_limit, voltage_limit);
  const sim::SimPlant plant(p);
  const double v = p.voltage_limit;
  const double h = options.step_s;
  if (!(h > 0.0)) throw std::invalid_argument("limit: the integration step must be > 0");

  // The target must be holdable at rest within the voltage limit.
  const double hold = -plant.acceleration(to_rad, 0.0, 0.0);  // what the thrust must supply at rest
  if (std::abs(hold) >
      std::abs(plant.acceleration(0.0, 0.0, plant.thrust_voltage(v)) - plant.acceleration(0.0, 0.0, 0.0))) {
    throw std::invalid_argument("limit: the target cannot be held within the voltage limit");
  }

  TransitionBound out;
  out.from_rad = from_rad;
  out.to_rad = to_rad;
  if (to_rad == from_rad) return out;
  const double direction = to_rad > from_rad ? 1.0 : -1.0;
  const auto overshoot = [&](double switch_s) {
    return direction * (bang_bang(plant, v, from_rad, direction, switch_s, h, nullptr).stop_pitch - to_rad);
  };
  // Bracket the switch time, then bisect: the stopping point grows with the time spent pushing.
  double lo = 0.0;
  double hi = 0.05;
  while (overshoot(hi) < 0.0) {
    lo = hi;
    hi *= 2.0;
    if (hi > 100.0) throw std::invalid_argument("limit: full voltage does not reach the target");
  }
  // The stopping point is smooth and monotone in the switch time: bracketed false position converges fast.
  const double x = ctl::illinois_root(overshoot, lo, hi, overshoot(lo), overshoot(hi), 100, 1e-13, 1e-12);
  out.switch_time_s = x;
  TrajectoryMeasure m;
  m.from = from_rad;
  m.to = to_rad;
  const BangBangResult r = bang_bang(plant, v, from_rad, direction, out.switch_time_s, h, &m);
  out.duration_s = r.stop_time;
  out.abs_error_integral_rad_s = m.error_integral;
  out.rise_time_s = (m.t10 >= 0.0 && m.t90 >= 0.0) ? m.t90 - m.t10 : 0.0;
  out.peak_rate_rad_s = m.peak_rate;
  return out;
}

TrackingLimit tracking_limit(const sim::PlantParams& plant, double voltage_limit,
                             const rt::ReferenceProfile& profile, const LimitOptions& options) {
  TrackingLimit out;
  out.duration_s = profile.duration_s();
  if (profile.segments().empty() || !(out.duration_s > 0.0))
    throw std::invalid_argument("limit: empty profile");
  if (!profile.piecewise_constant()) {
    throw std::invalid_argument("limit: profile '" + profile.name() +
                                "' is not piecewise constant: the no-preview limit is defined for steps");
  }
  double error = 0.0;
  const auto changes = profile.set_point_changes();
  for (std::size_t i = 0; i < changes.size(); ++i) {
    const auto& c = changes[i];
    TransitionBound b = time_optimal_transition(plant, voltage_limit, c.from_rad, c.to_rad, options);
    if (b.duration_s > c.hold_s) {
      throw std::invalid_argument("limit: set point " + std::to_string(i + 1) + " (" +
                                  std::to_string(c.hold_s) + " s at " + std::to_string(c.time_s) +
                                  " s) is shorter than the fastest transition into it");
    }
    error += b.abs_error_integral_rad_s;
    out.transitions.push_back(b);
  }
  out.mean_abs_error_rad = error / out.duration_s;
  return out;
}

}  // namespace aero2::eval
