#include "aero2/controllers/two_dof_lqi.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

namespace aero2::ctl {

StateSpace linearised_two_dof_model(const sim::TwoDofModel& model) {
  const sim::TwoDofLinearisation l = sim::linearise(model, sim::TwoDofState{});
  StateSpace s;
  s.a.resize(4, 4);
  s.b.resize(4, 2);
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) s.a(i, j) = l.a[i][j];
    for (int j = 0; j < 2; ++j) s.b(i, j) = l.b[i][j];
  }
  s.c = Eigen::MatrixXd::Zero(2, 4);
  s.c(0, 0) = 1.0;
  s.c(1, 1) = 1.0;
  return s;
}

StateSpace integral_augmented(const StateSpace& plant) {
  const Eigen::Index n = plant.a.rows();
  const Eigen::Index m = plant.b.cols();
  const Eigen::Index p = plant.c.rows();
  StateSpace s;
  s.a = Eigen::MatrixXd::Zero(n + p, n + p);
  s.a.topLeftCorner(n, n) = plant.a;
  s.a.bottomLeftCorner(p, n) = -plant.c;  // d x_i/dt = r − y
  s.b = Eigen::MatrixXd::Zero(n + p, m);
  s.b.topRows(n) = plant.b;
  s.c = Eigen::MatrixXd::Zero(p, n + p);
  s.c.leftCols(n) = plant.c;
  return s;
}

namespace {

// One axis' observer on [angle, rate, d] is pitch_observer_gain's with that axis' own stiffness and damping
// (its gain depends on A and c only; the input gain just completes the model).
Eigen::Vector3d axis_observer_gain(double stiffness, double damping, double input_gain, double period_s,
                                   const std::array<double, 3>& poles) {
  return pitch_observer_gain(sim::PitchModel{stiffness, damping, input_gain}, period_s,
                             std::vector<double>(poles.begin(), poles.end()));
}

}  // namespace

TwoDofLqi::TwoDofLqi(const TwoDofLqiParams& params) : params_(params) {
  const StateSpace aug = integral_augmented(linearised_two_dof_model(params_.model));
  a_aug_ = aug.a;
  b_aug_ = aug.b;
  Eigen::VectorXd q(6);
  for (int i = 0; i < 6; ++i) q(i) = params_.q[static_cast<std::size_t>(i)];
  const Eigen::MatrixXd r = Eigen::Vector2d(params_.r[0], params_.r[1]).asDiagonal();
  k_ = lqr_gain(aug.a, aug.b, q.asDiagonal().toDenseMatrix(), r);
  const auto& m = params_.model;
  pitch_gain_ = axis_observer_gain(m.pitch_gravity, m.pitch_damping, m.b_pp, params_.period_s,
                                   params_.pitch_observer_poles);
  yaw_gain_ = axis_observer_gain(0.0, m.yaw_damping, m.b_yy, params_.period_s, params_.yaw_observer_poles);
}

Eigen::VectorXcd TwoDofLqi::closed_loop_poles() const {
  const Eigen::Matrix<double, 6, 6> acl = a_aug_ - b_aug_ * k_;
  return acl.eigenvalues();
}

void TwoDofLqi::reset(const TwoDofMeasurement& m) noexcept {
  pitch_hat_ << m.pitch_rad, 0.0, 0.0;
  yaw_hat_ << m.yaw_rad, 0.0, 0.0;
  // Bumpless: −K·[θ, ψ, 0, 0, x_θ, x_ψ] = the applied voltages.
  const Eigen::Vector2d applied(m.applied_pitch_rotor_v, m.applied_yaw_rotor_v);
  const Eigen::Vector2d from_angles = k_.col(0) * m.pitch_rad + k_.col(1) * m.yaw_rad;
  const Eigen::Matrix2d k_int = k_.rightCols<2>();
  integral_ = k_int.partialPivLu().solve(-applied - from_angles);
  first_update_ = true;
}

void TwoDofLqi::estimate(const TwoDofMeasurement& m) noexcept {
  // Predict over one period with the nonlinear model (midpoint rule, as the 1-DOF LQI) holding the applied
  // voltages, then correct each axis with its own angle.
  const double h = params_.period_s;
  auto accel = [&](const sim::TwoDofState& x) {
    const sim::TwoDofAcceleration a =
        sim::two_dof_acceleration(params_.model, x, m.applied_pitch_rotor_v, m.applied_yaw_rotor_v);
    return Eigen::Vector2d(a.pitch + pitch_hat_(2), a.yaw + yaw_hat_(2));
  };
  const sim::TwoDofState x0{pitch_hat_(0), yaw_hat_(0), pitch_hat_(1), yaw_hat_(1)};
  const Eigen::Vector2d a1 = accel(x0);
  const sim::TwoDofState mid{x0.pitch_rad + 0.5 * h * x0.pitch_rate_rad_s,
                             x0.yaw_rad + 0.5 * h * x0.yaw_rate_rad_s, x0.pitch_rate_rad_s + 0.5 * h * a1(0),
                             x0.yaw_rate_rad_s + 0.5 * h * a1(1)};
  const Eigen::Vector2d a2 = accel(mid);
  const Eigen::Vector3d pitch_pred(x0.pitch_rad + h * mid.pitch_rate_rad_s, x0.pitch_rate_rad_s + h * a2(0),
                                   pitch_hat_(2));
  const Eigen::Vector3d yaw_pred(x0.yaw_rad + h * mid.yaw_rate_rad_s, x0.yaw_rate_rad_s + h * a2(1),
                                 yaw_hat_(2));
  pitch_hat_ = pitch_pred + pitch_gain_ * (m.pitch_rad - pitch_pred(0));
  yaw_hat_ = yaw_pred + yaw_gain_ * (m.yaw_rad - yaw_pred(0));
}

TwoDofVoltages TwoDofLqi::update(const TwoDofMeasurement& m, const TwoDofReference& r) noexcept {
  if (first_update_) {
    first_update_ = false;  // no history yet: the reset state's rates
  } else {
    estimate(m);
  }
  Eigen::Matrix<double, 6, 1> z;
  z << m.pitch_rad, m.yaw_rad, pitch_hat_(1), yaw_hat_(1), integral_(0), integral_(1);
  const Eigen::Vector2d u_unsat = -k_ * z;
  const Eigen::Vector2d error(r.pitch_rad - m.pitch_rad, r.yaw_rad - m.yaw_rad);
  const double limit = params_.voltage_limit;
  for (int i = 0; i < 2; ++i) {
    // Conditional integration: hold integrator i while a motor it would push further is saturated that way.
    bool hold = false;
    for (int j = 0; j < 2; ++j) {
      const double push = -k_(j, 4 + i) * error(i);
      if ((u_unsat(j) > limit && push > 0.0) || (u_unsat(j) < -limit && push < 0.0)) hold = true;
    }
    if (!hold) integral_(i) += error(i) * params_.period_s;
  }
  return TwoDofVoltages{std::clamp(u_unsat(0), -limit, limit), std::clamp(u_unsat(1), -limit, limit)};
}

}  // namespace aero2::ctl
