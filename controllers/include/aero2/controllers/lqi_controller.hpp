// LQI: LQR on the model augmented with the integral of the tracking error (paper §III-A, MATLAB `lqi`).
//
//   z = [θ, ω, x_i],  x_i = ∫(r − θ) dt,  u = −K·z,  K from the continuous-time LQ problem with Q, R.
//
// The pitch rate is not measured on the 1-DOF bench, and a raw 2-ms difference of a 0.18° encoder is a
// 1.5 rad/s jump per count (90 V at K₂ ≈ 90): the rate comes from an estimator chosen in YAML —
//   observer (default): a fixed-gain observer on [θ, ω, d] that predicts with the nonlinear model and the
//     applied voltage and corrects with the measured pitch; d absorbs imbalance and model error, so ω̂ has no
//     steady bias and little lag, while the correction bandwidth (the poles) sets how much quantisation noise
//     reaches the voltage;
//   filtered_derivative: a first-order low-pass on the difference quotient, model-free but lagging.
// Anti-windup: the integrator holds while the output is saturated in the direction the error pushes it.
//
// Construction synthesises the gains (not real-time safe); reset() and update() are real-time safe.
#pragma once

#include <Eigen/Dense>
#include <array>
#include <limits>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

enum class RateEstimator : std::uint8_t { observer, filtered_derivative };

struct LqiParams {
  sim::PitchModel model;  // design model
  double period_s = 0.002;
  std::array<double, 3> q{10.0, 1.0, 100.0};  // diag(Q) for [θ, ω, x_i]
  double r = 0.001;
  double voltage_limit = LoopFacts{}.voltage_limit;  // the saturation the anti-windup knows about
  RateEstimator estimator = RateEstimator::observer;
  std::vector<double> observer_poles{-4.0, -5.0, -6.0};  // continuous-time, rad/s
  double derivative_cutoff_hz = 3.0;
};

// Reads controllers.lqi; the design model and the voltage limit are the loop's (facts).
LqiParams parse_lqi(const config::ConfigNode& node, const LoopFacts& facts);

class LqiController final : public Controller {
 public:
  explicit LqiController(const LqiParams& params);

  std::string_view name() const noexcept override { return "lqi"; }
  double period_s() const noexcept override { return params_.period_s; }
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  // Runs the rate estimator on the measured pitch and applied voltage, and back-calculates the integrator so
  // that −K·[θ, ω̂, x_i] equals the voltage the loop commanded (integrator tracking).
  void track(const ControlInput& input) noexcept override;

  // K = [k_θ, k_ω, k_i] with u = −K·[θ, ω, x_i].
  const Eigen::RowVector3d& gain() const { return k_; }
  // Closed-loop poles of the continuous design (for docs and tests).
  Eigen::VectorXcd closed_loop_poles() const;
  double estimated_rate() const { return rate_estimate_; }
  double integrator() const { return integral_; }

 private:
  double estimate_rate(double pitch, double applied_voltage) noexcept;

  LqiParams params_;
  Eigen::Matrix3d a_aug_;
  Eigen::Vector3d b_aug_;
  Eigen::RowVector3d k_;
  Eigen::Vector3d observer_gain_;  // current-estimator form, for the discrete model at period_s
  Eigen::Vector3d x_hat_ = Eigen::Vector3d::Zero();  // [θ, ω, d]
  double integral_ = 0.0;
  double rate_estimate_ = 0.0;
  double last_pitch_ = 0.0;
  double derivative_alpha_ = 0.0;
  bool first_update_ = true;
  // This controller's previous output, NaN after reset() or track(): when the loop applied less than it
  // (the safety filter, docs/safety.md), the integrator holds in that direction as under saturation.
  double last_output_ = std::numeric_limits<double>::quiet_NaN();
  // Tracking: loop time of the last track() call (NaN: none since construction or the last update), and of
  // the last estimator step it made (the estimator steps at the controller's own period).
  double track_time_ = std::numeric_limits<double>::quiet_NaN();
  double track_step_time_ = 0.0;
  double track_voltage_sum_ = 0.0;  // applied voltage summed since that step (its mean drives the next one)
  int track_voltage_count_ = 0;
};

}  // namespace aero2::ctl
