#include "aero2/controllers/mpc_solver.hpp"

#include <IpIpoptApplication.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <string>

#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/mpc_problem.hpp"

namespace aero2::ctl {

namespace {

// One mutex for every Ipopt call in the process: MUMPS (dmumps_seq) keeps global state and Ipopt 3.11 does not
// serialise it, so two controllers solving on two threads could corrupt each other.
std::mutex& ipopt_mutex() {
  static std::mutex m;
  return m;
}

SolveStatus classify(Ipopt::ApplicationReturnStatus s, bool budget_exceeded) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return SolveStatus::optimal;
    case Ipopt::Solved_To_Acceptable_Level: return SolveStatus::acceptable;
    case Ipopt::Maximum_Iterations_Exceeded: return SolveStatus::iteration_limit;
    case Ipopt::Maximum_CpuTime_Exceeded: return SolveStatus::deadline;
    case Ipopt::User_Requested_Stop: return budget_exceeded ? SolveStatus::deadline : SolveStatus::failed;
    default: return SolveStatus::failed;
  }
}

}  // namespace

const char* to_string(SolveStatus s) noexcept {
  switch (s) {
    case SolveStatus::optimal: return "optimal";
    case SolveStatus::acceptable: return "acceptable";
    case SolveStatus::iteration_limit: return "iteration_limit";
    case SolveStatus::deadline: return "deadline";
    case SolveStatus::failed: return "failed";
  }
  return "unknown";
}

struct MpcSolver::Impl {
  Impl(const MpcParams& p, const MpcDesign& d) : params(p), design(d) {}
  MpcParams params;  // copies: the problem keeps references to these
  MpcDesign design;
  Ipopt::SmartPtr<MpcProblem> problem;
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app;
  int warm_mode = -1;  // options currently set for: 1 warm, 0 cold
  bool forget = false;

  void set_start_options(bool warm) {
    const int mode = warm ? 1 : 0;
    if (mode == warm_mode) return;
    auto opts = app->Options();
    opts->SetStringValue("warm_start_init_point", warm ? "yes" : "no");
    // A warm start is close to the solution: start the barrier parameter small and keep the shifted iterate
    // where it is instead of pushing it back to the centre (Ipopt's defaults are for cold starts).
    opts->SetNumericValue("mu_init", warm ? params.warm_start_mu : 0.1);
    warm_mode = mode;
  }

  Ipopt::ApplicationReturnStatus run(bool first) {
    try {
      return first ? app->OptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(problem)))
                   : app->ReOptimizeTNLP(Ipopt::SmartPtr<Ipopt::TNLP>(GetRawPtr(problem)));
    } catch (...) {
      return Ipopt::NonIpopt_Exception_Thrown;
    }
  }
};

MpcSolver::MpcSolver(const MpcParams& params, const MpcDesign& design) : impl_(std::make_unique<Impl>(params, design)) {
  Impl& s = *impl_;
  const std::lock_guard<std::mutex> lock(ipopt_mutex());
  if (s.params.formulation == MpcFormulation::condensed && s.params.prediction == MpcModel::linear) {
    s.problem = new CondensedMpcProblem(s.params, s.design);
  } else {
    s.problem = new SparseMpcProblem(s.params, s.design);
  }
  // No console journal at all: the solver never writes to stdout (and print_level/sb silence the rest).
  s.app = new Ipopt::IpoptApplication(/*create_console_out=*/false);
  auto opts = s.app->Options();
  const bool linear = s.params.prediction == MpcModel::linear;
  opts->SetIntegerValue("print_level", 0);
  opts->SetStringValue("sb", "yes");
  opts->SetStringValue("linear_solver", "mumps");
  opts->SetStringValue("hessian_constant", linear ? "yes" : "no");
  opts->SetStringValue("jac_c_constant", linear ? "yes" : "no");  // equality rows: the dynamics
  opts->SetStringValue("jac_d_constant", "yes");                   // inequality rows: the soft constraints
  opts->SetNumericValue("tol", s.params.tol);
  opts->SetIntegerValue("max_iter", s.params.max_iter);
  // Ipopt's own limit measures the whole process's CPU time (getrusage), so it only backs up our per-thread
  // budget (set_cpu_budget): one period is the most a solve may ever cost.
  opts->SetNumericValue("max_cpu_time", s.params.period_s);
  opts->SetStringValue("mu_strategy", s.params.mu_strategy);
  // The warm start keeps its multipliers and primal point nearly unchanged.
  opts->SetNumericValue("warm_start_bound_push", 1e-6);
  opts->SetNumericValue("warm_start_bound_frac", 1e-6);
  opts->SetNumericValue("warm_start_slack_bound_push", 1e-6);
  opts->SetNumericValue("warm_start_slack_bound_frac", 1e-6);
  opts->SetNumericValue("warm_start_mult_bound_push", 1e-6);
  // The problem is a well-scaled QP (weights of order 1e-2 … 1e3 and known): gradient-based scaling would
  // only rescale the objective by the slack weight and loosen the effective tolerance.
  opts->SetStringValue("nlp_scaling_method", "none");
  // An empty file name: do not read an ipopt.opt from the working directory.
  if (s.app->Initialize(std::string()) != Ipopt::Solve_Succeeded) throw DesignError("Ipopt: initialisation failed");
  s.set_start_options(false);
  // First solve from rest: declares the structure and lets MUMPS analyse it before the loop starts.
  SolveRequest rest;
  s.problem->set_request(rest);
  s.problem->prepare_start(false);
  s.problem->set_cpu_budget(1e9);
  const auto status = s.run(true);
  if (status != Ipopt::Solve_Succeeded && status != Ipopt::Solved_To_Acceptable_Level) {
    throw DesignError("Ipopt: the first solve (at rest) failed with status " + std::to_string(static_cast<int>(status)));
  }
}

MpcSolver::~MpcSolver() {
  if (!impl_) return;
  const std::lock_guard<std::mutex> lock(ipopt_mutex());
  impl_->app = nullptr;
  impl_->problem = nullptr;
}

SolveOutcome MpcSolver::solve(const SolveRequest& request) {
  Impl& s = *impl_;
  const std::lock_guard<std::mutex> lock(ipopt_mutex());
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = thread_cpu_seconds();
  SolveOutcome out;
  if (s.forget) {
    s.problem->forget_solution();
    s.forget = false;
  }
  s.problem->set_request(request);
  out.warm = s.problem->prepare_start(s.params.warm_start);
  s.set_start_options(out.warm);
  s.problem->set_cpu_budget(s.params.solve_budget_s());
  const Ipopt::ApplicationReturnStatus status = s.run(false);
  out.ipopt_status = static_cast<int>(status);
  out.status = classify(status, s.problem->budget_exceeded());
  out.iterations = s.problem->iterations();
  const double u0 = s.problem->solution().front();
  if (!std::isfinite(u0)) out.status = SolveStatus::failed;
  out.u0 = std::clamp(std::isfinite(u0) ? u0 : 0.0, -s.params.input_limit, s.params.input_limit);
  out.cpu_us = (thread_cpu_seconds() - c0) * 1e6;
  out.wall_us = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

void MpcSolver::forget_warm_start() { impl_->forget = true; }

void MpcSolver::inputs(std::span<double> u) const { impl_->problem->inputs(u); }
void MpcSolver::states(std::span<double> x) const { impl_->problem->states(x); }
double MpcSolver::max_slack() const { return impl_->problem->max_slack(); }
int MpcSolver::variables() const { return impl_->problem->variables(); }
int MpcSolver::constraints() const { return impl_->problem->constraints(); }
const MpcProblem& MpcSolver::problem() const { return *impl_->problem; }

}  // namespace aero2::ctl
