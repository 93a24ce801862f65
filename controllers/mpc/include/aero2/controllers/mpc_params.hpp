// Parameters of the paper's MPC (§III-B) and of its nonlinear variant, read from `controllers.mpc` in YAML.
//
// Everything the controller does is set here: the prediction model (linear ZOH, or the sin θ model for NMPC),
// horizon and weights, the observer design (pole placement or a steady-state Kalman gain), optional soft
// state constraints and the Ipopt set-up (formulation, limits, warm start). parse_mpc() checks every value
// and every cross-field condition at start-up, so a bad MPC section is a ConfigError with file, line and key.
// Not real-time safe (configuration only).
#pragma once

#include <Eigen/Dense>
#include <array>
#include <cstdint>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

// linear: the paper's MPC on the exact ZOH of the linearised model. nonlinear: NMPC on the sin θ model.
enum class MpcModel : std::uint8_t { linear, nonlinear };
// condensed: the inputs are the only decision variables (dense Hessian). sparse: inputs and states are
// variables, the dynamics are equality constraints (banded KKT system). NMPC is always sparse.
enum class MpcFormulation : std::uint8_t { condensed, sparse };
// poles: Ackermann pole placement of the observer error dynamics. kalman: the steady-state Kalman predictor
// gain for the given noise covariances (dual discrete Riccati equation).
enum class ObserverMethod : std::uint8_t { poles, kalman };
// The linear solver Ipopt factorises its KKT systems with. dense: LAPACK's Bunch–Kaufman LDLᵀ through MA27's
// interface (dense_kkt_solver.hpp), for the condensed formulation's small dense system. mumps: MUMPS 5.5, for
// the sparse formulation's banded system. automatic: dense for condensed, mumps for sparse.
enum class KktSolver : std::uint8_t { automatic, dense, mumps };

struct MpcParams {
  sim::PitchModel model;  // design model (identified parameters)
  MpcModel prediction = MpcModel::linear;
  double period_s = 0.02;
  int horizon = 60;
  Eigen::Matrix2d q = Eigen::Vector2d(10.0, 1.0).asDiagonal();  // stage weight on x − x_ss
  double r = 0.01;                                              // weight on (u − u_ss)²
  double input_limit = LoopFacts{}.voltage_limit;               // −input_limit ≤ u ≤ input_limit [V]

  // Observer on [θ, ω, d] (d: output disturbance, b_D = 0, c_D = 1).
  ObserverMethod observer = ObserverMethod::poles;
  // Continuous-time equivalents [rad/s]: the discrete error poles are z = exp(p·period).
  std::array<double, 3> observer_poles{-5.0, -6.0, -7.0};
  std::array<double, 3> process_noise{1e-7, 1e-5, 1e-6};  // kalman: diag of the covariance of w on [θ, ω, d]
  double measurement_noise = 3e-6;  // kalman: variance of the pitch measurement [rad²] (≈ 0.18° quantisation)

  // Optional soft state constraints on the predicted output y = θ + d and on ω (slack, heavy penalty).
  bool pitch_constrained = false;
  double pitch_min_rad = 0.0;
  double pitch_max_rad = 0.0;
  bool rate_constrained = false;
  double rate_limit_rad_s = 0.0;
  // The steady-state target is clamped this far inside the pitch range: a target exactly on the bound makes
  // the bound weakly active (zero slack and zero multiplier), where an interior-point method converges
  // slowly.
  double target_margin_rad = 0.2 * 3.14159265358979323846 / 180.0;
  double slack_linear = 1e3;     // ρ₁ Σ s  (exact penalty: the constraint holds whenever it can)
  double slack_quadratic = 1e3;  // ρ₂ Σ s² (keeps the Hessian of the slack block positive definite)

  // Ipopt.
  MpcFormulation formulation = MpcFormulation::condensed;
  KktSolver kkt_solver = KktSolver::automatic;  // `solver.linear_solver`; resolved by kkt_solver_for()
  int max_iter = 40;
  // Solve budget (thread CPU time) as a fraction of the period. The timing rule gives a solve the whole
  // period; the rest is margin for the hand-off and for the RT thread preempting the solver thread.
  double deadline_fraction = 0.75;
  // Under the virtual clock (aero2-eval, tests) the budget is max_iter alone unless this is set: thread CPU
  // time is not reproducible on a VM, whose host stalls of 10–100 ms the guest accounts to the running
  // thread (measured: a 7-iteration solve "used" 11.9 ms CPU under stress-ng), and an evaluation must give
  // the same answer twice. max_iter bounds a solve instead (40 × ≤ 0.41 ms per condensed iteration,
  // docs/mpc.md §2).
  bool virtual_clock_cpu_budget = false;
  double tol = 1e-8;
  bool warm_start = true;
  std::string mu_strategy = "adaptive";  // monotone | adaptive
  double warm_start_mu = 1e-4;           // mu_init used for a warm-started solve
  // A solve starts cold (LQR rollout, default barrier parameter) instead of warm when the steady-state input
  // of its target moved by more than this since the last solution [V] — i.e. after a reference step.
  double restart_target_change_v = 0.5;
  // Answer Ipopt's internal getrusage timers from a value cached at the start of each solve (mpc_solver.cpp
  // explains why; ≈ 2.7 ms of syscalls per solve on the measurement VM). false: Ipopt reads the real clock.
  bool cached_ipopt_timers = true;
  // Real time: 0 runs the solver thread under SCHED_OTHER; 1 … 98 under SCHED_FIFO at that priority (it
  // must be below the loop's own, see the daemon's configuration).
  int solver_thread_priority = 0;

  double solve_budget_s() const { return deadline_fraction * period_s; }
};

// The linear solver these parameters use (automatic resolved by the formulation): never `automatic`.
inline KktSolver kkt_solver_for(const MpcParams& p) {
  if (p.kkt_solver != KktSolver::automatic) return p.kkt_solver;
  return p.formulation == MpcFormulation::condensed ? KktSolver::dense : KktSolver::mumps;
}

// Reads controllers.mpc against the loop's facts: the input bound may not exceed the loop's safety clamp, the
// pitch range may not reach the loop's soft pitch limit (beyond which the loop faults), and a SCHED_FIFO
// solver thread must stay below the loop thread's priority.
MpcParams parse_mpc(const config::ConfigNode& node, const LoopFacts& facts);

}  // namespace aero2::ctl
