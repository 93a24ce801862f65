#include "aero2/controllers/fast_tracking_controller.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "aero2/controllers/bracketed_root.hpp"
#include "aero2/controllers/linear_design.hpp"

namespace aero2::ctl {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// A set-point change smaller than this is followed by the feedback alone: a plan for a fraction of a degree
// would be a few ticks of full voltage, a bump for nothing.
constexpr double kMinPlanRad = 0.5 * kDeg;

}  // namespace

FastTrackingParams parse_fast_tracking(const config::ConfigNode& node, const LoopFacts& facts) {
  FastTrackingParams p;
  p.model = facts.model;
  p.voltage_limit = facts.voltage_limit;
  p.period_s = node.number_in("period_ms", p.period_s * 1e3, 0.1, 100.0) * 1e-3;
  p.plan_voltage_fraction = node.number_in("plan_voltage_fraction", p.plan_voltage_fraction, 0.1, 1.0);
  p.brake_voltage_fraction = node.number_in("brake_voltage_fraction", p.brake_voltage_fraction, 0.1, 1.0);
  const auto q = node.numbers("Q", {p.q[0], p.q[1], p.q[2]}, 3);
  for (std::size_t i = 0; i < 3; ++i) {
    if (q[i] < 0.0) node.fail("Q", "weights must be ≥ 0");
    p.q[i] = q[i];
  }
  if (q[2] <= 0.0) node.fail("Q", "the integral weight Q[2] must be > 0 (offset-free at rest)");
  p.r = node.number("R", p.r);
  if (!(p.r > 0.0)) node.fail("R", "must be > 0");
  p.observer_poles = node.numbers("observer_poles", p.observer_poles, 3);
  for (double pole : p.observer_poles) {
    if (!(pole < 0.0)) node.fail("observer_poles", "poles must be real and < 0 rad/s (stable)");
    if (pole * p.period_s < -1.0)
      node.fail("observer_poles", "poles faster than 1/period are not realisable at this rate");
  }
  p.max_plan_s = node.number_in("max_plan_s", p.max_plan_s, 0.5, 20.0);
  return p;
}

FastTrackingController::FastTrackingController(const FastTrackingParams& params) : params_(params) {
  const StateSpace plant = linearised_pitch_model(params_.model);
  Eigen::Matrix3d a_aug = Eigen::Matrix3d::Zero();
  a_aug.topLeftCorner<2, 2>() = plant.a;
  a_aug(2, 0) = -1.0;
  Eigen::Vector3d b_aug(plant.b(0, 0), plant.b(1, 0), 0.0);
  const Eigen::Matrix3d q = Eigen::Vector3d(params_.q[0], params_.q[1], params_.q[2]).asDiagonal();
  Eigen::MatrixXd r(1, 1);
  r(0, 0) = params_.r;
  k_ = lqr_gain(a_aug, b_aug, q, r).row(0);

  // The same observer as the LQI's: [θ, ω, d], d a constant acceleration, current-estimator form.
  observer_gain_ = pitch_observer_gain(params_.model, params_.period_s, params_.observer_poles);

  plan_voltage_ = params_.plan_voltage_fraction * params_.voltage_limit;
  brake_voltage_ = params_.brake_voltage_fraction * params_.voltage_limit;
  max_plan_ticks_ = static_cast<std::int64_t>(std::ceil(params_.max_plan_s / params_.period_s));
}

FastTrackingController::Trajectory FastTrackingController::step(const Trajectory& x,
                                                                double u) const noexcept {
  // RK4 over one period: the plan and its execution use this same arithmetic, so the executed trajectory is
  // the planned one exactly.
  const auto& m = params_.model;
  const double h = params_.period_s;
  const auto f = [&](double th, double om) {
    return -m.damping * om - m.gravity * std::sin(th) + m.input_gain * u + disturbance_;
  };
  const double k1w = f(x.pitch, x.rate);
  const double k2t = x.rate + 0.5 * h * k1w;
  const double k2w = f(x.pitch + 0.5 * h * x.rate, k2t);
  const double k3t = x.rate + 0.5 * h * k2w;
  const double k3w = f(x.pitch + 0.5 * h * k2t, k3t);
  const double k4t = x.rate + h * k3w;
  const double k4w = f(x.pitch + h * k3t, k4t);
  return {x.pitch + h / 6.0 * (x.rate + 2.0 * k2t + 2.0 * k3t + k4t),
          x.rate + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)};
}

double FastTrackingController::planned_voltage(const Plan& plan, std::int64_t tick) const noexcept {
  const double whole = std::floor(plan.switch_ticks);
  const auto n = static_cast<std::int64_t>(whole);
  if (tick < n) return plan.direction * plan_voltage_;
  if (tick > n) return -plan.direction * brake_voltage_;
  // The switching tick: the ZOH average of pushing for the fraction f of the tick and braking for the rest.
  const double f = plan.switch_ticks - whole;
  return plan.direction * (f * plan_voltage_ - (1.0 - f) * brake_voltage_);
}

double FastTrackingController::stop_pitch(const Trajectory& from, double direction,
                                          double switch_ticks) const noexcept {
  Plan p;
  p.direction = direction;
  p.switch_ticks = switch_ticks;
  const auto n = static_cast<std::int64_t>(std::floor(switch_ticks));
  Trajectory x = from;
  for (std::int64_t k = 0; k < max_plan_ticks_; ++k) {
    if (k >= n && direction * x.rate <= 0.0) return x.pitch;  // braking starts at rest or moving away
    const Trajectory next = step(x, planned_voltage(p, k));
    if (k >= n && direction * next.rate <= 0.0) {
      const double f = x.rate / (x.rate - next.rate);  // the rate's zero inside this tick
      return x.pitch + f * (next.pitch - x.pitch);
    }
    x = next;
  }
  return from.pitch + direction * 1e3;  // never stops within the plan's length: counts as overshooting
}

void FastTrackingController::start_plan(double target) noexcept {
  // Direction: towards the target from where full braking now would bring the trajectory to rest.
  double rest = ref_.pitch;
  if (ref_.rate != 0.0) rest = stop_pitch(ref_, ref_.rate > 0.0 ? 1.0 : -1.0, 0.0);
  const double s = target >= rest ? 1.0 : -1.0;
  // The earliest switch: once pushing has turned the rate towards the target (0 when it already points
  // there).
  double lo = 0.0;
  {
    Trajectory x = ref_;
    Plan push;
    push.direction = s;
    push.switch_ticks = static_cast<double>(max_plan_ticks_);
    while (s * x.rate < 0.0 && lo < static_cast<double>(max_plan_ticks_)) {
      x = step(x, planned_voltage(push, 0));
      lo += 1.0;
    }
  }
  const auto g = [&](double ticks) { return s * (stop_pitch(ref_, s, ticks) - target); };
  double f_lo = g(lo);
  // First guess of the bracket's top: the double integrator's switch, √(distance / acceleration), with 30 %
  // to spare (gravity and damping change it by less over the ±40° range); widened until it brackets.
  const double accel = params_.model.input_gain * plan_voltage_;
  const double guess = std::sqrt(std::abs(target - ref_.pitch) / accel) / params_.period_s;
  const double cap = static_cast<double>(max_plan_ticks_);
  double hi = std::min(lo + 1.0 + 1.3 * guess, cap);
  double f_hi = g(hi);
  while (f_hi < 0.0 && hi < cap) {
    lo = hi;
    f_lo = f_hi;
    hi = std::min(1.5 * hi + 1.0, cap);
    f_hi = g(hi);
  }
  double x = f_hi < 0.0 ? hi : lo;
  if (f_lo < 0.0 && f_hi >= 0.0)
    x = illinois_root(g, lo, hi, f_lo, f_hi, params_.max_plan_iterations, 1e-7, 1e-6);
  plan_.active = true;
  plan_.target = target;
  plan_.direction = s;
  plan_.switch_ticks = x;
  plan_.tick = 0;
  ++plans_;
}

double FastTrackingController::hold_voltage(double pitch) const noexcept {
  const auto& m = params_.model;
  return (m.gravity * std::sin(pitch) - disturbance_) / m.input_gain;
}

void FastTrackingController::reset(const ControlInput& input) noexcept {
  const double since = input.time_s - track_time_;
  track_time_ = std::numeric_limits<double>::quiet_NaN();
  last_output_ = std::numeric_limits<double>::quiet_NaN();
  if (std::isfinite(since) && since >= 0.0 && since <= 2.0 * params_.period_s) {
    first_update_ = false;  // tracked until the previous tick: continue from that state
    return;
  }
  x_hat_ << input.pitch_rad, 0.0, 0.0;
  disturbance_ = 0.0;
  ref_ = {input.pitch_rad, 0.0};
  reference_ = input.pitch_rad;
  plan_ = Plan{};
  // Bumpless: at rest on the trajectory the law is hold_voltage + k_i·∫e; start the integral at the voltage
  // applied now.
  integral_ = (input.applied_voltage - hold_voltage(input.pitch_rad)) / -k_(2);
  first_update_ = true;
}

double FastTrackingController::estimate_rate(double pitch, double applied_voltage) noexcept {
  const auto& m = params_.model;
  const double h = params_.period_s;
  const double th = x_hat_(0);
  const double om = x_hat_(1);
  const double d = x_hat_(2);
  const auto accel = [&](double t, double w) {
    return -m.damping * w - m.gravity * std::sin(t) + m.input_gain * applied_voltage + d;
  };
  const double a1 = accel(th, om);
  const double om_mid = om + 0.5 * h * a1;
  const double a2 = accel(th + 0.5 * h * om, om_mid);
  const Eigen::Vector3d pred(th + h * om_mid, om + h * a2, d);
  x_hat_ = pred + observer_gain_ * (pitch - pred(0));
  return x_hat_(1);
}

void FastTrackingController::track(const ControlInput& input) noexcept {
  const double since = input.time_s - track_time_;
  if (std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s) {
    (void)estimate_rate(input.pitch_rad, input.applied_voltage);
  } else if (!(std::isnan(track_time_) && !first_update_)) {
    x_hat_ << input.pitch_rad, 0.0,
        0.0;  // neither tracking nor running until now: start from the measurement
  }
  track_time_ = input.time_s;
  last_output_ = std::numeric_limits<double>::quiet_NaN();
  plan_ = Plan{};
  disturbance_ = x_hat_(2);
  ref_ = {input.pitch_rad, x_hat_(1)};
  reference_ = input.pitch_rad;
  // The integrator is settled (∫e = 0: d̂ carries the offset in hold_voltage), as after a plan that ended
  // here: a takeover plans from (θ, ω̂) exactly as `fast` alone would from that state, and the loop's slew
  // limit makes the transition from the previous controller's voltage. (Back-calculating ∫e from the
  // commanded voltage added the previous controller's transient voltage to the whole plan: the plan's
  // braking was weakened or cancelled by it.)
  integral_ = 0.0;
}

ControlOutput FastTrackingController::update(const ControlInput& input) noexcept {
  track_time_ = std::numeric_limits<double>::quiet_NaN();  // running: a later track() continues from here
  const double pitch = input.pitch_rad;
  double rate = x_hat_(1);
  if (first_update_) {
    first_update_ = false;
  } else {
    rate = estimate_rate(pitch, input.applied_voltage);
  }

  if (input.reference_rad != reference_) {
    reference_ = input.reference_rad;
    if (std::abs(reference_ - ref_.pitch) > kMinPlanRad || plan_.active) {
      // The plan uses the disturbance estimated now; the integrator gives up the share of the holding voltage
      // that the estimate takes over, so the two do not count the same offset twice.
      const double d_new = x_hat_(2);
      integral_ += (d_new - disturbance_) / (params_.model.input_gain * -k_(2));
      disturbance_ = d_new;
      start_plan(reference_);
    } else {
      ref_ = {reference_, 0.0};
    }
  }

  double feedforward = 0.0;
  if (plan_.active) {
    feedforward = planned_voltage(plan_, plan_.tick);
  } else {
    feedforward = hold_voltage(ref_.pitch);
  }
  const double e_pitch = ref_.pitch - pitch;
  const double e_rate = ref_.rate - rate;
  const double u_unsat = feedforward + k_(0) * e_pitch + k_(1) * e_rate - k_(2) * integral_;
  const double limit = params_.voltage_limit;
  if (!plan_.active) {
    // Conditional integration (as the LQI's): hold while saturated in the direction the error pushes.
    const double push = -k_(2) * e_pitch;
    // Also while the loop's safety filter holds the output back (applied < asked, docs/safety.md).
    const bool held_high = input.applied_voltage < last_output_ - kHeldTolerance;
    const bool held_low = input.applied_voltage > last_output_ + kHeldTolerance;
    const bool wind_up =
        ((u_unsat > limit || held_high) && push > 0.0) || ((u_unsat < -limit || held_low) && push < 0.0);
    if (!wind_up) integral_ += e_pitch * params_.period_s;
  }
  const double u = std::clamp(u_unsat, -limit, limit);
  last_output_ = u;

  // Advance the trajectory to the next update; a plan ends when its rate returns to zero at the target.
  if (plan_.active) {
    const auto n = static_cast<std::int64_t>(std::floor(plan_.switch_ticks));
    const Trajectory next = step(ref_, feedforward);
    const bool stopped = plan_.tick >= n && plan_.direction * next.rate <= 0.0;
    ++plan_.tick;
    if (stopped || plan_.tick >= max_plan_ticks_) {
      plan_.active = false;
      ref_ = {plan_.target, 0.0};
    } else {
      ref_ = next;
    }
  }
  return ControlOutput{u, std::isfinite(u) ? UpdateStatus::ok : UpdateStatus::fault};
}

}  // namespace aero2::ctl
