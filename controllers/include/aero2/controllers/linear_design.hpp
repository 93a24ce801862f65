// Linear control design used at configure time by LQI and MPC: exact zero-order-hold discretisation,
// continuous and discrete algebraic Riccati equations (SLICOT SB02MD, Debian's libslicot), LQ gains and
// observer pole placement. Not real-time safe (allocates); nothing here runs in the loop.
#pragma once

#include <Eigen/Dense>
#include <stdexcept>
#include <vector>

#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

class DesignError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct StateSpace {
  Eigen::MatrixXd a;
  Eigen::MatrixXd b;
  Eigen::MatrixXd c;
};

// The paper's linearisation at u = 0 (eq. 2): A = [[0, 1], [−gravity, −damping]], b = [0, input_gain], c =
// [1, 0].
StateSpace linearised_pitch_model(const sim::PitchModel& model);

// Exact ZOH: [A_d B_d; 0 I] = expm([A B; 0 0]·T).
StateSpace discretise_zoh(const StateSpace& continuous, double period_s);

// Stabilising solution X of A'X + XA − XBR⁻¹B'X + Q = 0 (continuous) or
// X = A'XA − A'XB(R + B'XB)⁻¹B'XA + Q (discrete). Throws DesignError when none exists.
Eigen::MatrixXd solve_care(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                           const Eigen::MatrixXd& r);
Eigen::MatrixXd solve_dare(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                           const Eigen::MatrixXd& r);

// LQ gains: K = R⁻¹B'X (continuous, MATLAB lqr) and K = (R + B'XB)⁻¹B'XA (discrete, MATLAB dlqr).
Eigen::MatrixXd lqr_gain(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                         const Eigen::MatrixXd& r, Eigen::MatrixXd* riccati = nullptr);
Eigen::MatrixXd dlqr_gain(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                          const Eigen::MatrixXd& r, Eigen::MatrixXd* riccati = nullptr);

// Observer gain L (n×1) for a single-output pair (A, c) such that eig(A − L·c) are the given real poles
// (Ackermann's formula). Throws DesignError when (A, c) is not observable.
// Current-estimator gain of the pitch observer on [θ, ω, d] (d a constant acceleration: imbalance and model
// error) at the given period, with the given continuous-time real poles (rad/s): the LQI's and fast's
// estimator. x̂ = x̂⁻ + L·(θ − θ̂⁻) after a prediction with the model.
Eigen::Vector3d pitch_observer_gain(const sim::PitchModel& model, double period_s,
                                    const std::vector<double>& continuous_poles);

Eigen::VectorXd place_observer(const Eigen::MatrixXd& a, const Eigen::RowVectorXd& c,
                               const std::vector<double>& poles);

// Whether a symmetric matrix is positive (semi)definite, for configuration checks.
bool is_positive_definite(const Eigen::MatrixXd& m);
bool is_positive_semidefinite(const Eigen::MatrixXd& m);

}  // namespace aero2::ctl
