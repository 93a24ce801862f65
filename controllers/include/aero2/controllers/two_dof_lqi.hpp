// MIMO LQI for the 2-DOF Aero 2 (docs/two-dof.md): LQR on the linearised 2-DOF model (sim/two_dof_model.hpp)
// augmented with one integrator per axis, the 1-DOF LQI (lqi_controller.hpp, paper §III-A) in matrix form.
//
//   z = [θ, ψ, θ̇, ψ̇, x_θ, x_ψ],  x_θ = ∫(r_θ − θ) dt,  x_ψ = ∫(r_ψ − ψ) dt,  [v_p, v_y] = −K·z,
//
// K (2×6) from the continuous-time LQ problem with diagonal Q, R (linear_design.hpp's lqr_gain). The rates
// come from one observer per axis on [angle, rate, d] (d a constant acceleration: imbalance and model error),
// the 1-DOF LQI's estimator (pitch_observer_gain) on each axis' own dynamics: the 2-DOF model's A is
// block-diagonal per axis (the coupling is all in B, i.e. through the known voltages), so the two observers
// are exact and independent. They predict with the nonlinear 2-DOF model and both applied voltages.
// Anti-windup per integrator: it holds while a motor is saturated in the direction its error pushes that
// motor.
//
// Construction synthesises the gains (not real-time safe); reset() and update() are real-time safe
// (fixed-size Eigen, no allocation).
#pragma once

#include <Eigen/Dense>
#include <array>

#include "aero2/controllers/linear_design.hpp"
#include "aero2/sim/two_dof_model.hpp"

namespace aero2::ctl {

// The 2-DOF model linearised at rest at 0 (sim::linearise), as a StateSpace with c = [I₂ 0] (both angles
// measured).
StateSpace linearised_two_dof_model(const sim::TwoDofModel& model);

// The model with one integrator of (r − y) per output appended: [A 0; −C 0], [B; 0], c = [C 0]. What the LQI
// designs on, for any (A, B, C).
StateSpace integral_augmented(const StateSpace& plant);

struct TwoDofLqiParams {
  sim::TwoDofModel model;  // design model
  double period_s = 0.002;
  std::array<double, 6> q{80.0, 20.0, 3.0, 2.0, 300.0, 30.0};  // diag(Q) for [θ, ψ, θ̇, ψ̇, x_θ, x_ψ]
  std::array<double, 2> r{0.002, 0.003};                       // diag(R) for [v_p, v_y]
  double voltage_limit = 24.0;
  std::array<double, 3> pitch_observer_poles{-4.0, -5.0, -6.0};  // continuous-time [rad/s]
  std::array<double, 3> yaw_observer_poles{-4.0, -5.0, -6.0};
};

// Both encoders' angles and the voltages the loop applied in the last period.
struct TwoDofMeasurement {
  double pitch_rad = 0.0;
  double yaw_rad = 0.0;
  double applied_pitch_rotor_v = 0.0;
  double applied_yaw_rotor_v = 0.0;
};

struct TwoDofReference {
  double pitch_rad = 0.0;
  double yaw_rad = 0.0;
};

struct TwoDofVoltages {
  double pitch_rotor = 0.0;  // motor 0
  double yaw_rotor = 0.0;    // motor 1
};

class TwoDofLqi {
 public:
  explicit TwoDofLqi(const TwoDofLqiParams& params);

  double period_s() const noexcept { return params_.period_s; }
  // At rest where the measurement says, integrators chosen so that the output equals the applied voltages
  // (bumpless).
  void reset(const TwoDofMeasurement& m) noexcept;
  TwoDofVoltages update(const TwoDofMeasurement& m, const TwoDofReference& r) noexcept;

  const Eigen::Matrix<double, 2, 6>& gain() const { return k_; }
  Eigen::VectorXcd closed_loop_poles() const;
  // Estimated [θ̇, ψ̇] and the integrators [x_θ, x_ψ].
  Eigen::Vector2d estimated_rates() const { return {pitch_hat_(1), yaw_hat_(1)}; }
  Eigen::Vector2d integrators() const { return integral_; }

 private:
  void estimate(const TwoDofMeasurement& m) noexcept;

  TwoDofLqiParams params_;
  Eigen::Matrix<double, 6, 6> a_aug_;
  Eigen::Matrix<double, 6, 2> b_aug_;
  Eigen::Matrix<double, 2, 6> k_;
  Eigen::Vector3d pitch_gain_;  // current-estimator gains at period_s
  Eigen::Vector3d yaw_gain_;
  Eigen::Vector3d pitch_hat_ = Eigen::Vector3d::Zero();  // [θ, θ̇, d_θ]
  Eigen::Vector3d yaw_hat_ = Eigen::Vector3d::Zero();    // [ψ, ψ̇, d_ψ]
  Eigen::Vector2d integral_ = Eigen::Vector2d::Zero();
  bool first_update_ = true;
};

}  // namespace aero2::ctl
