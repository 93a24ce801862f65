// Ipopt, set up once for one MPC problem and then re-solved every period with a new initial state.
//
// The constructor builds the TNLP for the chosen formulation, sets the options (print_level 0, sb yes,
// hessian/jacobian constant for the linear model, the linear solver, tolerances and the iteration and
// CPU-time limits derived from the period) and runs one solve from rest so that the structure is declared
// and analysed before the loop starts. solve() then calls ReOptimizeTNLP, warm-started from the previous
// solution shifted by one step.
//
// Linear solver: the dense LDLᵀ of dense_kkt_solver.hpp for the condensed formulation (reentrant), MUMPS for
// the sparse one. MUMPS is not thread-safe and Ipopt 3.11 does not serialise it: every Ipopt call of a
// solver on MUMPS goes through one process-wide mutex (the evaluation runs several controllers on parallel
// threads). The time a solve waits for that mutex is not part of its measured solve time or its CPU budget.
//
// Nothing here is real-time safe: Ipopt allocates during a solve. The controller calls solve() on its worker
// thread (real time) or inline (virtual clock).
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "aero2/controllers/mpc_design.hpp"
#include "aero2/controllers/mpc_params.hpp"
#include "aero2/controllers/mpc_solve.hpp"

namespace aero2::ctl {

class MpcProblem;

class MpcSolver {
 public:
  // Not real-time safe. Throws DesignError when Ipopt cannot be set up or the first solve fails.
  MpcSolver(const MpcParams& params, const MpcDesign& design);
  ~MpcSolver();
  MpcSolver(const MpcSolver&) = delete;
  MpcSolver& operator=(const MpcSolver&) = delete;

  SolveOutcome solve(const SolveRequest& request);
  // The next solve starts cold (after a controller reset).
  void forget_warm_start();

  // The last solve's plan: u_0 … u_{N−1}, predicted x_1 … x_N (2N), and the largest slack (0 when the soft
  // constraints hold along the whole plan).
  void inputs(std::span<double> u) const;
  void states(std::span<double> x) const;
  double max_slack() const;
  int variables() const;
  int constraints() const;
  const MpcProblem& problem() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace aero2::ctl
