#include "aero2/controllers/lqi_controller.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "aero2/controllers/linear_design.hpp"

namespace aero2::ctl {

LqiParams parse_lqi(const config::ConfigNode& node, const LoopFacts& facts) {
  LqiParams p;
  p.model = facts.model;
  p.voltage_limit = facts.voltage_limit;
  p.period_s = node.number_in("period_ms", p.period_s * 1e3, 0.1, 1000.0) * 1e-3;
  const auto q = node.numbers("Q", {p.q[0], p.q[1], p.q[2]}, 3);
  for (std::size_t i = 0; i < 3; ++i) {
    if (q[i] < 0.0)
      node.fail("Q", "weights must be ≥ 0 (Q is the diagonal of a positive semidefinite matrix)");
    p.q[i] = q[i];
  }
  if (q[2] <= 0.0)
    node.fail("Q", "the integral weight Q[2] must be > 0, or the integrator is unobservable in the cost");
  p.r = node.number("R", p.r);
  if (!(p.r > 0.0)) node.fail("R", "must be > 0 (R is positive definite)");
  const std::string est = node.choice("rate_estimator", "observer", {"observer", "filtered_derivative"});
  p.estimator = est == "observer" ? RateEstimator::observer : RateEstimator::filtered_derivative;
  p.observer_poles = node.numbers("observer_poles", p.observer_poles, 3);
  for (double pole : p.observer_poles) {
    if (!(pole < 0.0)) node.fail("observer_poles", "poles must be real and < 0 rad/s (stable)");
    if (pole * p.period_s < -1.0)
      node.fail("observer_poles", "poles faster than 1/period are not realisable at this rate");
  }
  p.derivative_cutoff_hz =
      node.number_in("derivative_cutoff_hz", p.derivative_cutoff_hz, 0.01, 0.45 / p.period_s);
  return p;
}

LqiController::LqiController(const LqiParams& params) : params_(params) {
  const StateSpace plant = linearised_pitch_model(params_.model);
  a_aug_.setZero();
  a_aug_.topLeftCorner<2, 2>() = plant.a;
  a_aug_(2, 0) = -1.0;  // d x_i/dt = r − θ
  b_aug_ << plant.b(0, 0), plant.b(1, 0), 0.0;
  const Eigen::Matrix3d q = Eigen::Vector3d(params_.q[0], params_.q[1], params_.q[2]).asDiagonal();
  Eigen::MatrixXd r(1, 1);
  r(0, 0) = params_.r;
  const Eigen::MatrixXd k = lqr_gain(a_aug_, b_aug_, q, r);
  k_ = k.row(0);

  // Observer on [θ, ω, d] with d a constant acceleration, discretised at the controller's period.
  observer_gain_ = pitch_observer_gain(params_.model, params_.period_s, params_.observer_poles);

  const double wc = 2.0 * std::numbers::pi * params_.derivative_cutoff_hz;
  derivative_alpha_ = 1.0 - std::exp(-wc * params_.period_s);
}

Eigen::VectorXcd LqiController::closed_loop_poles() const {
  const Eigen::Matrix3d acl = a_aug_ - b_aug_ * k_;
  return acl.eigenvalues();
}

void LqiController::reset(const ControlInput& input) noexcept {
  // Tracked up to the previous tick: the estimator follows the plant and the integrator reproduces the
  // voltage applied then; the next update simply continues the law (u_k = u_{k−1} − K·Δz), which stays a
  // closed loop however often the operator switches.
  const double since = input.time_s - track_time_;
  if (std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s) {
    first_update_ = false;
    track_time_ = std::numeric_limits<double>::quiet_NaN();
    return;
  }
  track_time_ = std::numeric_limits<double>::quiet_NaN();
  x_hat_ << input.pitch_rad, 0.0, 0.0;
  rate_estimate_ = 0.0;
  last_pitch_ = input.pitch_rad;
  // Bumpless: choose x_i so that −K·[θ, 0, x_i] equals the voltage applied now.
  integral_ = -(input.applied_voltage + k_(0) * input.pitch_rad) / k_(2);
  first_update_ = true;
  last_output_ = std::numeric_limits<double>::quiet_NaN();
}

double LqiController::estimate_rate(double pitch, double applied_voltage) noexcept {
  const double h = params_.period_s;
  if (params_.estimator == RateEstimator::filtered_derivative) {
    const double raw = (pitch - last_pitch_) / h;
    rate_estimate_ += derivative_alpha_ * (raw - rate_estimate_);
    last_pitch_ = pitch;
    return rate_estimate_;
  }
  // Predict over one period with the nonlinear model (midpoint rule; the period is ≪ the plant's time
  // constants), holding the voltage that was applied, then correct with the new pitch.
  const auto& m = params_.model;
  const double th = x_hat_(0);
  const double om = x_hat_(1);
  const double d = x_hat_(2);
  auto accel = [&](double t, double w) {
    return -m.damping * w - m.gravity * std::sin(t) + m.input_gain * applied_voltage + d;
  };
  const double a1 = accel(th, om);
  const double th_mid = th + 0.5 * h * om;
  const double om_mid = om + 0.5 * h * a1;
  const double a2 = accel(th_mid, om_mid);
  Eigen::Vector3d pred(th + h * om_mid, om + h * a2, d);
  const double innovation = pitch - pred(0);
  x_hat_ = pred + observer_gain_ * innovation;
  rate_estimate_ = x_hat_(1);
  return rate_estimate_;
}

void LqiController::track(const ControlInput& input) noexcept {
  const double pitch = input.pitch_rad;
  const double since = input.time_s - track_time_;
  if (!(std::isfinite(since) && since > 0.0 && since <= 2.0 * params_.period_s)) {
    if (std::isnan(track_time_) && !first_update_) {
      // It ran until the previous tick: its estimator is current, continue from it.
    } else {
      x_hat_ << pitch, 0.0, 0.0;
      rate_estimate_ = 0.0;
      last_pitch_ = pitch;
    }
    track_step_time_ = input.time_s;
    track_voltage_sum_ = 0.0;
    track_voltage_count_ = 0;
  } else {
    track_voltage_sum_ += input.applied_voltage;
    ++track_voltage_count_;
    // The estimator is discretised at the controller's period: step it there, with the mean voltage of
    // the period (its zero-order-hold equivalent when another controller changed it in between).
    if (input.time_s - track_step_time_ >= params_.period_s * (1.0 - 1e-6)) {
      (void)estimate_rate(pitch, track_voltage_sum_ / track_voltage_count_);
      track_step_time_ = input.time_s;
      track_voltage_sum_ = 0.0;
      track_voltage_count_ = 0;
    }
  }
  track_time_ = input.time_s;
  last_output_ = std::numeric_limits<double>::quiet_NaN();
  // The integrator is preset to the value that holds the beam where it is: −K·[θ, 0, x_i] = the holding
  // voltage at θ (the model's, with the observer's disturbance estimate). A takeover then is the LQI's own
  // response from the tracked state (θ, ω̂) with a settled integrator — what the LQI alone does after a
  // reference step from there. At rest this reproduces the applied voltage (bumpless); in motion the
  // output differs from the previous controller's, and the loop's slew limit makes the transition.
  // Back-calculating x_i from the commanded voltage instead (integrator tracking) put the previous
  // controller's transient into the integrator: after a takeover from the paper PPO pushing at +16 V the
  // LQI braked with −19 V instead of −24 V and overshot 8° beyond its own envelope (issue 10, seed 1020).
  const double d = params_.estimator == RateEstimator::observer ? x_hat_(2) : 0.0;
  const auto& m = params_.model;
  const double hold = (m.gravity * std::sin(pitch) - d) / m.input_gain;
  integral_ = -(hold + k_(0) * pitch) / k_(2);
}

ControlOutput LqiController::update(const ControlInput& input) noexcept {
  const double pitch = input.pitch_rad;
  track_time_ = std::numeric_limits<double>::quiet_NaN();  // running: track() continues from this state
  double rate = 0.0;
  if (first_update_) {
    // The first update after reset has no history: use the reset state.
    rate = rate_estimate_;
    first_update_ = false;
  } else {
    rate = estimate_rate(pitch, input.applied_voltage);
  }
  const double error = input.reference_rad - pitch;
  const double u_unsat = -(k_(0) * pitch + k_(1) * rate + k_(2) * integral_);
  const double limit = params_.voltage_limit;
  // Conditional integration: integrate unless saturated and the error would drive further into saturation.
  const double du_from_integral = -k_(2) * error;  // sign of the change the integral would cause
  // The loop's safety filter held the last output back (applied < asked): the same as saturation there.
  const bool held_high = input.applied_voltage < last_output_ - kHeldTolerance;
  const bool held_low = input.applied_voltage > last_output_ + kHeldTolerance;
  const bool saturated_high = (u_unsat > limit || held_high) && du_from_integral > 0.0;
  const bool saturated_low = (u_unsat < -limit || held_low) && du_from_integral < 0.0;
  if (!saturated_high && !saturated_low) integral_ += error * params_.period_s;
  const double u = std::clamp(u_unsat, -limit, limit);
  last_output_ = u;
  return ControlOutput{u, std::isfinite(u) ? UpdateStatus::ok : UpdateStatus::fault};
}

}  // namespace aero2::ctl
