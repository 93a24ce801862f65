#include "aero2/controllers/mpc_design.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "aero2/controllers/linear_design.hpp"

namespace aero2::ctl {

namespace {

Eigen::Vector3d observer_gain_from_poles(const Eigen::Matrix3d& a, const Eigen::RowVector3d& c,
                                         const MpcParams& params) {
  std::vector<double> z;
  for (double p : params.observer_poles) z.push_back(std::exp(p * params.period_s));
  return place_observer(a, c, z);
}

// Steady-state Kalman predictor gain: the dual DARE on (Ã', c̃), L = Ã Σ c̃' (c̃ Σ c̃' + V)⁻¹.
Eigen::Vector3d observer_gain_kalman(const Eigen::Matrix3d& a, const Eigen::RowVector3d& c,
                                     const MpcParams& params) {
  const Eigen::MatrixXd w =
      Eigen::Vector3d(params.process_noise[0], params.process_noise[1], params.process_noise[2]).asDiagonal();
  Eigen::MatrixXd v(1, 1);
  v(0, 0) = params.measurement_noise;
  const Eigen::MatrixXd sigma = solve_dare(a.transpose(), c.transpose(), w, v);
  const double s = (c * sigma * c.transpose())(0, 0) + params.measurement_noise;
  return a * sigma * c.transpose() / s;
}

}  // namespace

MpcDesign design_mpc(const MpcParams& params) {
  if (params.horizon < 1) throw DesignError("horizon must be ≥ 1");
  if (!(params.r > 0.0)) throw DesignError("R must be > 0");
  if (!is_positive_semidefinite(params.q)) throw DesignError("Q must be positive semidefinite");
  MpcDesign d;
  const StateSpace plant = discretise_zoh(linearised_pitch_model(params.model), params.period_s);
  d.a = plant.a;
  d.b = plant.b.col(0);
  d.q = params.q;
  d.r = params.r;
  Eigen::MatrixXd r(1, 1);
  r(0, 0) = params.r;
  Eigen::MatrixXd p;
  const Eigen::MatrixXd k = dlqr_gain(plant.a, plant.b, params.q, r, &p);
  d.k = k.row(0);
  d.p = p;

  // Augmented model for the observer: [x; d], b_D = 0, c_D = 1.
  Eigen::Matrix3d a_aug = Eigen::Matrix3d::Identity();
  a_aug.topLeftCorner<2, 2>() = d.a;
  a_aug(0, 2) = 0.0;
  a_aug(1, 2) = 0.0;
  const Eigen::RowVector3d c_aug(1.0, 0.0, 1.0);
  d.observer_gain = params.observer == ObserverMethod::poles ? observer_gain_from_poles(a_aug, c_aug, params)
                                                             : observer_gain_kalman(a_aug, c_aug, params);
  const Eigen::Matrix3d a_err = a_aug - d.observer_gain * c_aug;
  const Eigen::Vector3cd eig = a_err.eigenvalues();
  std::vector<double> moduli{std::abs(eig(0)), std::abs(eig(1)), std::abs(eig(2))};
  std::sort(moduli.begin(), moduli.end());
  d.observer_poles = Eigen::Vector3d(moduli[0], moduli[1], moduli[2]);
  if (!(moduli[2] < 1.0) || !d.observer_gain.allFinite()) {
    throw DesignError("observer: the error dynamics are not stable (|z| = " + std::to_string(moduli[2]) +
                      ")");
  }

  // Steady-state target: [[I − A_d, −b_d], [c', 0]] [x_ss; u_ss] = [0; r − d].
  Eigen::Matrix3d m = Eigen::Matrix3d::Zero();
  m.topLeftCorner<2, 2>() = Eigen::Matrix2d::Identity() - d.a;
  m.block<2, 1>(0, 2) = -d.b;
  m(2, 0) = 1.0;
  Eigen::FullPivLU<Eigen::Matrix3d> lu(m);
  if (!lu.isInvertible()) {
    throw DesignError(
        "steady-state target: [[I − A_d, −b_d], [c', 0]] is singular (the model has an integrator)");
  }
  d.target_map = lu.solve(Eigen::Vector3d(0.0, 0.0, 1.0));
  d.kappa = params.model.gravity / params.model.input_gain;

  // Condensed prediction matrices.
  const Eigen::Index n = params.horizon;
  d.phi.resize(2 * n, 2);
  d.gamma = Eigen::MatrixXd::Zero(2 * n, n);
  Eigen::Matrix2d a_pow = d.a;
  std::vector<Eigen::Vector2d> a_pow_b(static_cast<std::size_t>(n));  // A^i b
  Eigen::Vector2d ab = d.b;
  for (Eigen::Index i = 0; i < n; ++i) {
    d.phi.block<2, 2>(2 * i, 0) = a_pow;
    a_pow = d.a * a_pow;
    a_pow_b[static_cast<std::size_t>(i)] = ab;
    ab = d.a * ab;
  }
  for (Eigen::Index i = 0; i < n; ++i) {     // x_{i+1}
    for (Eigen::Index j = 0; j <= i; ++j) {  // u_j
      d.gamma.block<2, 1>(2 * i, j) = a_pow_b[static_cast<std::size_t>(i - j)];
    }
  }
  Eigen::MatrixXd qbar_gamma(2 * n, n);  // Q̄ Γ
  Eigen::MatrixXd qbar_phi(2 * n, 2);    // Q̄ Φ
  Eigen::MatrixXd qbar_ones(2 * n, 2);   // Q̄ (1 ⊗ I)
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Matrix2d& w = i + 1 < n ? d.q : d.p;
    qbar_gamma.middleRows(2 * i, 2) = w * d.gamma.middleRows(2 * i, 2);
    qbar_phi.middleRows(2 * i, 2) = w * d.phi.middleRows(2 * i, 2);
    qbar_ones.middleRows(2 * i, 2) = w;
  }
  d.hessian = 2.0 * (d.gamma.transpose() * qbar_gamma + params.r * Eigen::MatrixXd::Identity(n, n));
  d.hessian = 0.5 * (d.hessian + d.hessian.transpose());
  d.grad_x0 = 2.0 * d.gamma.transpose() * qbar_phi;
  d.grad_xss = -2.0 * d.gamma.transpose() * qbar_ones;
  d.grad_uss = -2.0 * params.r;
  return d;
}

SteadyTarget steady_target(const MpcDesign& design, const MpcParams& params, double reference,
                           double disturbance) noexcept {
  double r = reference;
  if (params.pitch_constrained) {
    r = std::clamp(r, params.pitch_min_rad + params.target_margin_rad,
                   params.pitch_max_rad - params.target_margin_rad);
  }
  SteadyTarget t;
  if (params.prediction == MpcModel::linear) {
    const Eigen::Vector3d v = design.target_map * (r - disturbance);
    t.x = v.head<2>();
    t.u = v(2);
  } else {
    const double theta = r - disturbance;
    t.x = Eigen::Vector2d(theta, 0.0);
    t.u = design.kappa * std::sin(theta);
  }
  return t;
}

Eigen::Vector2d predict_state(const MpcDesign& design, MpcModel model, const Eigen::Vector2d& x,
                              double u) noexcept {
  double v = u;
  if (model == MpcModel::nonlinear) v += design.kappa * (x(0) - std::sin(x(0)));
  return design.a * x + design.b * v;
}

Eigen::Vector3d observer_step(const MpcDesign& design, MpcModel model, const Eigen::Vector3d& x_hat, double u,
                              double y) noexcept {
  const double innovation = y - (x_hat(0) + x_hat(2));
  Eigen::Vector3d next;
  next.head<2>() = predict_state(design, model, x_hat.head<2>(), u);
  next(2) = x_hat(2);
  return next + design.observer_gain * innovation;
}

double lqr_fallback(const MpcDesign& design, const MpcParams& params, const Eigen::Vector2d& x,
                    const SteadyTarget& target) noexcept {
  const double u = target.u - design.k.dot(x - target.x);
  return std::clamp(u, -params.input_limit, params.input_limit);
}

}  // namespace aero2::ctl
