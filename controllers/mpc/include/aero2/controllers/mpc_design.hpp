// The configure-time design of the MPC (paper §III-B) and the small real-time-safe pieces of arithmetic the
// controller runs every period (observer step, steady-state target, fallback law).
//
//   x_{k+1} = A_d x_k + b_d u_k,  y_k = c'x_k + d_k,  d_{k+1} = d_k        (b_D = 0, c_D = 1)
//   [x_ss; u_ss] = [[I − A_d, −b_d], [c', 0]]⁻¹ [0; r − d]
//   min Σ_{i=1}^{N−1} ‖x_i − x_ss‖²_Q + ‖x_N − x_ss‖²_P + Σ_{i=0}^{N−1} R (u_i − u_ss)²,  |u_i| ≤ u_max
//
// with P the discrete Riccati solution (MATLAB dlqr), so that without active bounds the first input equals
// the terminal LQR law u_ss − K (x_0 − x_ss): the fallback law and an independent check of the solver.
//
// NMPC keeps the same exact ZOH for the linear part and adds the sin θ residual held over the step:
//   x_{k+1} = A_d x_k + b_d (u_k + κ (θ_k − sin θ_k)),  κ = gravity / input_gain,
// i.e. the linear ZOH of dω/dt = … − gravity·sin θ with the difference gravity·(θ − sin θ) treated as an
// input held over the 20-ms step. Its derivatives are exact and cheap (γ(θ) = θ − sin θ, γ' = 1 − cos θ,
// γ'' = sin θ); its steady state u_ss = κ sin θ_ss is the true one.
//
// design_mpc() allocates and may throw DesignError (not real-time safe). The free functions below it work on
// fixed-size Eigen types and are real-time safe.
#pragma once

#include <Eigen/Dense>

#include "aero2/controllers/mpc_params.hpp"

namespace aero2::ctl {

struct MpcDesign {
  Eigen::Matrix2d a;  // A_d
  Eigen::Vector2d b;  // b_d
  Eigen::Matrix2d q;  // stage weight
  Eigen::Matrix2d p;  // terminal weight (DARE)
  double r = 0.0;
  Eigen::RowVector2d k;           // dlqr gain, u = u_ss − k (x − x_ss)
  Eigen::Vector3d observer_gain;  // L of x̂⁺ = Ã x̂ + b̃ u + L (y − c̃' x̂), predictor form (the paper's)
  Eigen::Vector3d observer_poles;  // |eig(Ã − L c̃')| sorted, for docs and tests (discrete, real parts)
  Eigen::Vector3d target_map;      // linear: [x_ss; u_ss] = target_map · (r − d)
  double kappa = 0.0;              // gravity / input_gain (NMPC residual scale)

  // Condensed prediction X = Φ x₀ + Γ U with X = [x_1; …; x_N], and the condensed QP ½U'HU + gᵀU with
  // g = G_x0 x₀ + G_xss x_ss + G_uss u_ss. Built for every design (tests use them as an independent oracle).
  Eigen::MatrixXd phi;       // 2N × 2
  Eigen::MatrixXd gamma;     // 2N × N
  Eigen::MatrixXd hessian;   // N × N, H = 2 (Γ'Q̄Γ + R I), Q̄ = blkdiag(Q, …, Q, P)
  Eigen::MatrixXd grad_x0;   // N × 2, 2 Γ'Q̄Φ
  Eigen::MatrixXd grad_xss;  // N × 2, −2 Γ'Q̄ (1 ⊗ I)
  double grad_uss = 0.0;     // every entry of the u_ss column: −2 R
};

MpcDesign design_mpc(const MpcParams& params);

struct SteadyTarget {
  Eigen::Vector2d x;
  double u = 0.0;
};

// The steady state that puts the output y = θ + d at r (r is first clamped into the soft pitch range when
// there is one: an admissible target). Real-time safe.
SteadyTarget steady_target(const MpcDesign& design, const MpcParams& params, double reference,
                           double disturbance) noexcept;

// One prediction step of the model used by the controller (linear, or with the sin θ residual). RT-safe.
Eigen::Vector2d predict_state(const MpcDesign& design, MpcModel model, const Eigen::Vector2d& x,
                              double u) noexcept;

// The paper's Luenberger observer in predictor form: x̂_{k+1|k} from x̂_{k|k−1}, the input applied over the
// period and the measurement y_k. For NMPC the prediction uses the nonlinear model (extended, fixed gain).
// Real-time safe.
Eigen::Vector3d observer_step(const MpcDesign& design, MpcModel model, const Eigen::Vector3d& x_hat, double u,
                              double y) noexcept;

// The saturated terminal-LQR law u_ss − K (x − x_ss), the fallback when a solve is missing. Real-time safe.
double lqr_fallback(const MpcDesign& design, const MpcParams& params, const Eigen::Vector2d& x,
                    const SteadyTarget& target) noexcept;

}  // namespace aero2::ctl
