#include "aero2/rt/safety_filter.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace aero2::rt {

namespace {
// Bisection steps for the least intervention: 2·limit / 2^20 ≈ 46 µV at 24 V, far below any effect.
constexpr int kBisectionSteps = 20;
}  // namespace

SafetyFilter::SafetyFilter(const SafetyConfig& config, double base_period_s, double voltage_limit)
    : config_(config), dt_(base_period_s), limit_(voltage_limit) {
  if (!(dt_ > 0.0)) throw std::invalid_argument("safety filter: base period must be > 0");
  if (!(limit_ > 0.0)) throw std::invalid_argument("safety filter: voltage limit must be > 0");
  if (!(config_.envelope_min_rad < 0.0 && config_.envelope_max_rad > 0.0))
    throw std::invalid_argument("safety filter: the envelope must contain 0");
  if (!(config_.envelope_max_rad < 1.5 && config_.envelope_min_rad > -1.5))
    throw std::invalid_argument("safety filter: the envelope must lie within ±85°");
  if (!(config_.relative_error >= 0.0 && config_.relative_error < 1.0))
    throw std::invalid_argument("safety filter: relative model error must be in [0, 1)");
  if (!(config_.absolute_error_rad_s2 >= 0.0))
    throw std::invalid_argument("safety filter: absolute model error must be ≥ 0");
  if (!(config_.pitch_quantum_rad >= 0.0))
    throw std::invalid_argument("safety filter: pitch quantum must be ≥ 0");
  const auto n = static_cast<std::size_t>(std::lround(config_.rate_window_s / dt_));
  if (n < 1 || n >= kMaxWindow)
    throw std::invalid_argument("safety filter: the rate window must span 1 to " +
                                std::to_string(kMaxWindow - 1) + " base ticks");
  window_ = n;
  // Full opposite voltage must decelerate the beam everywhere inside the envelope under the margins, or the
  // capacity below is no bound (docs/safety.md): the weakest point is the far edge, gravity against braking.
  const double rho = config_.relative_error;
  const double thrust = config_.input_gain * limit_;
  const double c = (1.0 - rho) * thrust - std::max(0.0, config_.absolute_error_rad_s2 - rho * thrust);
  const double far = std::max(-config_.envelope_min_rad, config_.envelope_max_rad);
  if (config_.enabled && !(c - (1.0 + rho) * config_.gravity * std::sin(far) > 0.0))
    throw std::invalid_argument(
        "safety filter: with these model-error margins the voltage limit cannot decelerate the beam at the "
        "envelope's edge (narrow the envelope or check the margins)");
}

double SafetyFilter::model_error(double pitch, double rate, double u) const noexcept {
  const double scale = config_.input_gain * std::abs(u) + config_.gravity * std::abs(std::sin(pitch)) +
                       config_.damping * std::abs(rate);
  return std::max(config_.relative_error * scale, config_.absolute_error_rad_s2);
}

void SafetyFilter::observe(double pitch_rad, double applied_voltage) noexcept {
  if (!std::isfinite(pitch_rad)) return;
  const double q = config_.pitch_quantum_rad;
  if (count_ > 0) {
    // The model's acceleration over the tick that just ended, at the previous tick's state (pitch at the
    // middle of its quantum, the rate estimate then), and a bound on its error: the model error, the
    // pitch's quantum in sin θ, the rate estimate's error in the damping, the change of the state within
    // the tick, and the voltage of the tick before for the part of the tick before the write took effect.
    const double u = std::isfinite(applied_voltage) ? applied_voltage : 0.0;
    const double p = pitch_ + 0.5 * q;
    const double a = config_.input_gain * u - config_.gravity * std::sin(p) - config_.damping * rate_;
    const double within_tick = config_.gravity * (std::abs(rate_) + rate_error_) * dt_ +
                               config_.input_gain * std::abs(u - last_applied_);
    const double e =
        model_error(p, rate_, u) + config_.gravity * q + config_.damping * rate_error_ + within_tick;
    accel_[next_] = a;
    error_[next_] = e;
    last_applied_ = u;
  }
  history_[next_] = pitch_rad;
  pitch_ = pitch_rad;
  next_ = (next_ + 1) % kMaxWindow;
  count_ = std::min(count_ + 1, kMaxWindow);
  if (!ready()) return;
  // θ_k − θ_{k−N} = T·ω_k − ∫ a(r)·(r − t_{k−N}) dr over the window: the interval ending at tick k−N+1+i
  // carries the weight dt²·(i + ½). The quantisation contributes less than one quantum to the difference.
  const std::size_t newest = (next_ + kMaxWindow - 1) % kMaxWindow;
  const std::size_t oldest = (newest + kMaxWindow - window_) % kMaxWindow;
  const double span = static_cast<double>(window_) * dt_;
  double correction = 0.0;
  double bound = 0.0;
  for (std::size_t i = 0; i < window_; ++i) {
    const std::size_t slot = (oldest + 1 + i) % kMaxWindow;
    const double w = (static_cast<double>(i) + 0.5) * dt_ * dt_;
    correction += w * accel_[slot];
    bound += w * error_[slot];
  }
  rate_ = (history_[newest] - history_[oldest] + correction) / span;
  rate_error_ = (q + bound) / span;
}

double SafetyFilter::braking_capacity(double pitch, double edge) const noexcept {
  if (!(pitch < edge)) return 0.0;
  const double rho = config_.relative_error;
  const double thrust = config_.input_gain * limit_;
  // a_min(θ) = (1−ρ)·k·U − b' + g·sin θ·(1−ρ for sin θ > 0, 1+ρ otherwise), b' = max(0, b − ρ·k·U): the
  // error bound max(ρ·S, b) with S ≥ k·U under full voltage; damping only helps and is left out.
  const double c = (1.0 - rho) * thrust - std::max(0.0, config_.absolute_error_rad_s2 - rho * thrust);
  double capacity = c * (edge - pitch);
  const double g = config_.gravity;
  if (edge > 0.0) {
    const double from = std::max(pitch, 0.0);
    capacity += (1.0 - rho) * g * (std::cos(from) - std::cos(edge));
  }
  if (pitch < 0.0) {
    const double to = std::min(edge, 0.0);
    capacity += (1.0 + rho) * g * (std::cos(pitch) - std::cos(to));
  }
  return capacity;
}

double SafetyFilter::max_acceleration(double pitch, double rate, double u) const noexcept {
  // Damping decelerates a beam moving towards +edge: left out then (a bound), kept when it pushes.
  // Evaluated at the worst corner, not at the true state: the true pitch lies below it by up to a quantum
  // plus the rate error over the two ticks, the true rate by up to twice the rate error; the slack covers
  // what that changes in the gravity, damping and error terms.
  const double slack = (1.0 + config_.relative_error) *
                       (config_.gravity * (config_.pitch_quantum_rad + 2.0 * dt_ * rate_error_) +
                        2.0 * config_.damping * rate_error_);
  return config_.input_gain * u - config_.gravity * std::sin(pitch) + config_.damping * std::max(0.0, -rate) +
         model_error(pitch, rate, u) + slack;
}

bool SafetyFilter::viable(double pitch, double rate, double previous, double u, double edge) const noexcept {
  // Two ticks at the worst-case acceleration: the voltage on the wire until this tick's write takes effect
  // (at most one tick), then the candidate for one tick; from then on full opposite voltage must stop the
  // beam.
  double p = pitch;
  double w = rate;
  double peak = p;
  for (const double v : {previous, u}) {
    const double a = max_acceleration(p, w, v);
    const double w_next = w + a * dt_;
    // The highest pitch within the tick: at its end, or where the rate crosses zero.
    if (w > 0.0 && w_next < 0.0 && a < 0.0) peak = std::max(peak, p + w * w / (-2.0 * a));
    p += w * dt_ + 0.5 * a * dt_ * dt_;
    w = w_next;
    peak = std::max(peak, p);
  }
  if (peak > edge) return false;
  if (w <= 0.0) return true;
  return 0.5 * w * w <= braking_capacity(p, edge);
}

double SafetyFilter::highest_viable(double pitch, double rate, double previous, double wanted,
                                    double edge) const noexcept {
  if (viable(pitch, rate, previous, wanted, edge)) return wanted;
  double lo = -limit_;
  if (!viable(pitch, rate, previous, lo, edge)) return lo;  // beyond what braking can promise: brake fully
  double hi = wanted;
  // viable() is monotonic in u (the worst-case acceleration increases with u): bisection on [lo, hi].
  for (int i = 0; i < kBisectionSteps; ++i) {
    const double mid = 0.5 * (lo + hi);
    if (viable(pitch, rate, previous, mid, edge)) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  return lo;
}

SafetyFilter::Result SafetyFilter::filter(double wanted, double previous) const noexcept {
  if (!config_.enabled || !ready() || !std::isfinite(wanted)) return {wanted, false};
  const double q = config_.pitch_quantum_rad;
  const double e = rate_error_;
  // The upper edge: the highest pitch and rate the measurement allows.
  const double high = highest_viable(pitch_ + q, rate_ + e, previous, wanted, config_.envelope_max_rad);
  // The lower edge, mirrored (θ → −θ, ω → −ω, u → −u): the same condition.
  const double low = -highest_viable(-pitch_, -rate_ + e, -previous, -wanted, -config_.envelope_min_rad);
  double v = wanted;
  const bool cut_high = high < wanted;
  const bool cut_low = low > wanted;
  if (cut_high && cut_low) {
    v = rate_ >= 0.0 ? high : low;  // both edges at risk (a tight envelope): brake the motion there is
  } else if (cut_high) {
    v = high;
  } else if (cut_low) {
    v = low;
  }
  return {v, cut_high || cut_low};
}

}  // namespace aero2::rt
