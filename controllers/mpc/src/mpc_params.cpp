#include "aero2/controllers/mpc_params.hpp"

#include <cmath>
#include <numbers>
#include <string>

#include "aero2/controllers/linear_design.hpp"

namespace aero2::ctl {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

void parse_observer(const config::ConfigNode& node, MpcParams& p) {
  const std::string method = node.choice("method", "poles", {"poles", "kalman"});
  p.observer = method == "poles" ? ObserverMethod::poles : ObserverMethod::kalman;
  const auto poles = node.numbers("poles", {p.observer_poles.begin(), p.observer_poles.end()}, 3);
  for (std::size_t i = 0; i < 3; ++i) {
    if (!(poles[i] < 0.0)) node.fail("poles", "poles must be real and < 0 rad/s (a stable observer)");
    if (poles[i] * p.period_s < -5.0) {
      node.fail("poles",
                "poles faster than 5/period put the discrete poles at ≈ 0: not meaningful at this rate");
    }
    for (std::size_t j = 0; j < i; ++j) {
      // Ackermann's formula is exact for repeated poles too, but coincident poles make the gain sensitive.
      if (std::abs(poles[i] - poles[j]) < 1e-6) node.fail("poles", "poles must be distinct");
    }
    p.observer_poles[i] = poles[i];
  }
  const auto w = node.numbers("process_noise", {p.process_noise.begin(), p.process_noise.end()}, 3);
  for (std::size_t i = 0; i < 3; ++i) {
    if (!(w[i] >= 0.0)) node.fail("process_noise", "variances must be ≥ 0");
    p.process_noise[i] = w[i];
  }
  if (!(w[2] > 0.0)) {
    node.fail("process_noise", "the disturbance variance (third entry) must be > 0, or d is never estimated");
  }
  p.measurement_noise = node.number("measurement_noise", p.measurement_noise);
  if (!(p.measurement_noise > 0.0)) node.fail("measurement_noise", "must be > 0 (a variance)");
}

void parse_constraints(const config::ConfigNode& node, MpcParams& p, double loop_pitch_limit_rad) {
  if (node.has("pitch_range_deg")) {
    const auto range = node.numbers("pitch_range_deg", 2);
    p.pitch_constrained = true;
    p.pitch_min_rad = range[0] * kDeg;
    p.pitch_max_rad = range[1] * kDeg;
    if (!(range[0] < range[1])) node.fail("pitch_range_deg", "needs [min, max] with min < max");
    if (!(range[0] < 0.0 && range[1] > 0.0)) {
      node.fail("pitch_range_deg", "must contain the rest position 0 (the loop starts there)");
    }
    if (std::max(-p.pitch_min_rad, p.pitch_max_rad) >= loop_pitch_limit_rad) {
      node.fail("pitch_range_deg", "must lie inside the loop's soft limit loop.pitch_limit_deg");
    }
    p.target_margin_rad = node.number_in("target_margin_deg", p.target_margin_rad / kDeg, 0.0, 10.0) * kDeg;
    if (2.0 * p.target_margin_rad >= p.pitch_max_rad - p.pitch_min_rad) {
      node.fail("target_margin_deg", "the margin leaves no admissible target inside pitch_range_deg");
    }
    // Holding the beam at the edge of the range must be possible within the input bound.
    const double hold =
        p.model.gravity * std::sin(std::max(-p.pitch_min_rad, p.pitch_max_rad)) / p.model.input_gain;
    if (hold > p.input_limit) {
      node.fail("pitch_range_deg", "holding the beam at the range's edge needs " + std::to_string(hold) +
                                       " V, beyond the input limit: the bounds are infeasible");
    }
  }
  if (node.has("pitch_rate_limit_deg_s")) {
    p.rate_constrained = true;
    p.rate_limit_rad_s = node.number("pitch_rate_limit_deg_s") * kDeg;
    if (!(p.rate_limit_rad_s > 0.0))
      node.fail("pitch_rate_limit_deg_s", "must be > 0 (a symmetric |ω| bound)");
  }
  const auto slack = node.numbers("slack_weights", {p.slack_linear, p.slack_quadratic}, 2);
  if (!(slack[0] > 0.0 && slack[1] > 0.0)) {
    node.fail("slack_weights", "[linear, quadratic] penalty weights must both be > 0");
  }
  p.slack_linear = slack[0];
  p.slack_quadratic = slack[1];
}

void parse_solver(const config::ConfigNode& node, MpcParams& p) {
  // auto: condensed for the paper's input-only problem, sparse as soon as a state constraint is on (the
  // condensed form needs a dense row per constrained step; measured in docs/mpc.md).
  const std::string form = node.choice("formulation", "auto", {"auto", "condensed", "sparse"});
  const bool state_constraints = p.pitch_constrained || p.rate_constrained;
  if (form == "auto") {
    p.formulation = state_constraints || p.prediction == MpcModel::nonlinear ? MpcFormulation::sparse
                                                                             : MpcFormulation::condensed;
  } else {
    p.formulation = form == "condensed" ? MpcFormulation::condensed : MpcFormulation::sparse;
  }
  if (p.prediction == MpcModel::nonlinear && p.formulation == MpcFormulation::condensed &&
      node.has("formulation")) {
    node.fail("formulation", "the nonlinear model (NMPC) needs the sparse formulation (states as variables)");
  }
  if (p.prediction == MpcModel::nonlinear) p.formulation = MpcFormulation::sparse;
  // auto: the dense solver for the condensed formulation (a dense 60 × 60 system, where MUMPS's fixed cost
  // per call dominates), MUMPS for the sparse one (a banded system of a few hundred rows; docs/mpc.md §3).
  const std::string kkt = node.choice("linear_solver", "auto", {"auto", "dense", "mumps"});
  p.kkt_solver = kkt == "auto" ? KktSolver::automatic : kkt == "dense" ? KktSolver::dense : KktSolver::mumps;
  p.max_iter = static_cast<int>(node.integer_in("max_iter", p.max_iter, 1, 3000));
  p.deadline_fraction = node.number_in("deadline_fraction", p.deadline_fraction, 0.01, 0.95);
  p.tol = node.number_in("tol", p.tol, 1e-12, 1e-2);
  p.warm_start = node.boolean("warm_start", p.warm_start);
  p.mu_strategy = node.choice("mu_strategy", p.mu_strategy, {"monotone", "adaptive"});
  p.warm_start_mu = node.number_in("warm_start_mu", p.warm_start_mu, 1e-12, 1.0);
  p.restart_target_change_v = node.number_in("restart_target_change_v", p.restart_target_change_v, 0.0, 1e3);
  p.solver_thread_priority =
      static_cast<int>(node.integer_in("thread_priority", p.solver_thread_priority, 0, 98));
  p.virtual_clock_cpu_budget =
      node.choice("virtual_clock_budget", "iterations", {"iterations", "cpu_time"}) == "cpu_time";
  p.cached_ipopt_timers = node.choice("ipopt_timers", "cached", {"cached", "real"}) == "cached";
}

}  // namespace

MpcParams parse_mpc(const config::ConfigNode& node, const LoopFacts& facts) {
  const double voltage_limit = facts.voltage_limit;
  MpcParams p;
  p.model = facts.model;
  p.period_s = node.number_in("period_ms", p.period_s * 1e3, 0.1, 1000.0) * 1e-3;
  const std::string m = node.choice("model", "linear", {"linear", "nonlinear"});
  p.prediction = m == "linear" ? MpcModel::linear : MpcModel::nonlinear;
  p.horizon = static_cast<int>(node.integer_in("horizon", p.horizon, 1, 1000));

  const auto q = node.numbers("Q", {p.q(0, 0), p.q(1, 1)}, 0);
  if (q.size() == 2) {
    p.q = Eigen::Vector2d(q[0], q[1]).asDiagonal();
  } else if (q.size() == 4) {
    p.q << q[0], q[1], q[2], q[3];
  } else {
    node.fail("Q", "expected 2 numbers (the diagonal) or 4 (a 2×2 matrix, row-major)");
  }
  if (!is_positive_semidefinite(p.q) || (p.q - p.q.transpose()).cwiseAbs().maxCoeff() > 1e-12) {
    node.fail("Q", "must be symmetric positive semidefinite");
  }
  if (!(p.q(0, 0) > 0.0))
    node.fail("Q", "the pitch weight Q[0][0] must be > 0, or tracking is not in the cost");
  p.r = node.number("R", p.r);
  if (!(p.r > 0.0)) node.fail("R", "must be > 0 (R is positive definite)");
  p.input_limit = node.number("input_limit", voltage_limit);
  if (!(p.input_limit > 0.0))
    node.fail("input_limit", "must be > 0 V: −limit ≤ u ≤ limit would be infeasible");
  if (p.input_limit > voltage_limit) {
    node.fail("input_limit", "must not exceed the loop's safety clamp loop.voltage_limit");
  }

  parse_observer(node.child_or_empty("observer"), p);
  parse_constraints(node.child_or_empty("constraints"), p, facts.pitch_limit_rad);
  const config::ConfigNode solver = node.child_or_empty("solver");
  parse_solver(solver, p);
  // A SCHED_FIFO solver thread at or above the loop's priority could preempt the base tick with a solve.
  if (p.solver_thread_priority > 0 && p.solver_thread_priority >= facts.rt_priority) {
    solver.fail("thread_priority", "must be below rt.priority (" + std::to_string(facts.rt_priority) +
                                       ") so that a solve never preempts the 2-ms loop");
  }
  return p;
}

}  // namespace aero2::ctl
