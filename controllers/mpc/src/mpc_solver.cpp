#include "aero2/controllers/mpc_solver.hpp"

#include <dlfcn.h>
#include <sys/resource.h>

#include <IpIpoptApplication.hpp>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <string>

#include "aero2/controllers/dense_kkt_solver.hpp"
#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/mumps_lock.hpp"
#include "mpc_problem.hpp"

// ---------------------------------------------------------------------------------------------------------------
// Ipopt 3.11 times every internal task with getrusage(RUSAGE_SELF) — CpuTime() and SysTime() at the start and
// end of each timed task, about 540 calls in a two-iteration solve (strace -c). That is a syscall which
// iterates over every thread of the process; on the 2-core VM this project is measured on one call costs
// ≈ 5 µs, i.e. ≈ 2.7 ms of a 3.6-ms solve (docs/mpc.md). Ipopt uses these times only for its timing
// statistics (never printed here) and for max_cpu_time (replaced by our own per-thread budget), so while a
// thread is inside MpcSolver::solve() its getrusage calls are answered from the value read when the solve
// began. Every other caller, and every other thread, reaches the C library's getrusage unchanged. If the
// executable does not export this definition (interposition is a link-time matter), Ipopt simply uses the
// real one.
namespace {
thread_local bool t_cache_rusage = false;
thread_local struct rusage t_cached_rusage {};

using GetrusageFn = int (*)(__rusage_who_t, struct rusage*);
GetrusageFn real_getrusage() noexcept {
  static const GetrusageFn fn = [] {
    void* sym = dlsym(RTLD_NEXT, "getrusage");
    GetrusageFn f = nullptr;
    std::memcpy(&f, &sym, sizeof f);
    return f;
  }();
  return fn;
}
[[maybe_unused]] const GetrusageFn kResolvedAtStart =
    real_getrusage();  // resolve before any solver thread runs
}  // namespace

extern "C" int getrusage(__rusage_who_t who, struct rusage* usage) noexcept {
  if (t_cache_rusage && usage != nullptr) {
    *usage = t_cached_rusage;
    return 0;
  }
  const GetrusageFn fn = real_getrusage();
  if (fn == nullptr) {
    errno = ENOSYS;
    return -1;
  }
  return fn(who, usage);
}

namespace aero2::ctl {

namespace {

// Turns the cached answers on for the current thread for the lifetime of a solve.
class CachedRusage {
 public:
  explicit CachedRusage(bool enabled) : enabled_(enabled) {
    if (!enabled_) return;
    const GetrusageFn fn = real_getrusage();
    if (fn == nullptr || fn(RUSAGE_SELF, &t_cached_rusage) != 0) t_cached_rusage = {};
    t_cache_rusage = true;
  }
  ~CachedRusage() {
    if (enabled_) t_cache_rusage = false;
  }
  CachedRusage(const CachedRusage&) = delete;
  CachedRusage& operator=(const CachedRusage&) = delete;

 private:
  bool enabled_;
};

// Ipopt itself keeps its state per application (its one global, TaggedObject's tag counter, is thread-local
// in 3.11) and the dense KKT solver is reentrant, so solvers on the dense solver run side by side; MUMPS
// needs the process-wide mumps_mutex() (mumps_lock.hpp).
// Held for an Ipopt call of a solver that uses MUMPS; a no-op for one on the dense solver.
std::unique_lock<std::mutex> lock_if_mumps(KktSolver kkt) {
  if (kkt == KktSolver::mumps) return std::unique_lock<std::mutex>(mumps_mutex());
  return {};
}

SolveStatus classify(Ipopt::ApplicationReturnStatus s, bool budget_exceeded) {
  switch (s) {
    case Ipopt::Solve_Succeeded:
      return SolveStatus::optimal;
    case Ipopt::Solved_To_Acceptable_Level:
      return SolveStatus::acceptable;
    case Ipopt::Maximum_Iterations_Exceeded:
      return SolveStatus::iteration_limit;
    case Ipopt::Maximum_CpuTime_Exceeded:
      return SolveStatus::deadline;
    case Ipopt::User_Requested_Stop:
      return budget_exceeded ? SolveStatus::deadline : SolveStatus::failed;
    default:
      return SolveStatus::failed;
  }
}

}  // namespace

const char* to_string(SolveStatus s) noexcept {
  switch (s) {
    case SolveStatus::optimal:
      return "optimal";
    case SolveStatus::acceptable:
      return "acceptable";
    case SolveStatus::iteration_limit:
      return "iteration_limit";
    case SolveStatus::deadline:
      return "deadline";
    case SolveStatus::failed:
      return "failed";
  }
  return "unknown";
}

struct MpcSolver::Impl {
  Impl(const MpcParams& p, const MpcDesign& d) : params(p), design(d) {}
  MpcParams params;  // copies: the problem keeps references to these
  MpcDesign design;
  Ipopt::SmartPtr<MpcProblem> problem;
  Ipopt::SmartPtr<Ipopt::TNLP> tnlp;  // the same object as Ipopt's interface type, made once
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
      return first ? app->OptimizeTNLP(tnlp) : app->ReOptimizeTNLP(tnlp);
    } catch (...) {
      return Ipopt::NonIpopt_Exception_Thrown;
    }
  }
};

MpcSolver::MpcSolver(const MpcParams& params, const MpcDesign& design)
    : impl_(std::make_unique<Impl>(params, design)) {
  Impl& s = *impl_;
  const auto lock = lock_if_mumps(kkt_solver_for(s.params));
  if (s.params.formulation == MpcFormulation::condensed && s.params.prediction == MpcModel::linear) {
    s.problem = new CondensedMpcProblem(s.params, s.design);
  } else {
    s.problem = new SparseMpcProblem(s.params, s.design);
  }
  s.tnlp = GetRawPtr(s.problem);
  // No console journal at all: the solver never writes to stdout (and print_level/sb silence the rest).
  s.app = new Ipopt::IpoptApplication(/*create_console_out=*/false);
  auto opts = s.app->Options();
  const bool linear = s.params.prediction == MpcModel::linear;
  opts->SetIntegerValue("print_level", 0);
  opts->SetStringValue("sb", "yes");
  if (kkt_solver_for(s.params) == KktSolver::dense) {
    // Ipopt's MA27 interface, answered by our dense LDLᵀ (dense_kkt_solver.hpp); MC19 scaling is an HSL
    // routine we do not provide, and this small well-scaled system does not need it.
    register_dense_kkt_solver();
    opts->SetStringValue("linear_solver", "ma27");
    opts->SetStringValue("linear_system_scaling", "none");
  } else {
    opts->SetStringValue("linear_solver", "mumps");
  }
  opts->SetStringValue("hessian_constant", linear ? "yes" : "no");
  opts->SetStringValue("jac_c_constant", linear ? "yes" : "no");  // equality rows: the dynamics
  opts->SetStringValue("jac_d_constant", "yes");                  // inequality rows: the soft constraints
  opts->SetNumericValue("tol", s.params.tol);
  opts->SetIntegerValue("max_iter", s.params.max_iter);
  // The CPU-time limit is our own (MpcProblem::set_cpu_budget, checked every iteration on the solving
  // thread's clock). Ipopt 3.11's max_cpu_time cannot serve: it counts the whole process's CPU time from the
  // first OptimizeTNLP, so under ReOptimizeTNLP it fires at iteration 0 once the process has used that much
  // CPU.
  opts->SetNumericValue("max_cpu_time", 1e6);
  opts->SetStringValue("mu_strategy", s.params.mu_strategy);
  // Measured on the 80-s profile (docs/mpc.md): with the adaptive strategy the LOQO oracle needs no extra
  // linear solves per iteration (the quality-function default needs several); one MUMPS call costs a fixed
  // ≈ 50 k instructions in MUMPS 5.5 whatever the size, so fewer calls is what makes a solve cheaper.
  // Iterative refinement and MUMPS's scaling are not needed for this small, well-scaled KKT system.
  opts->SetStringValue("mu_oracle", "loqo");
  opts->SetIntegerValue("min_refinement_steps", 0);
  opts->SetIntegerValue("mumps_scaling", 0);
  opts->SetIntegerValue("mumps_permuting_scaling", 0);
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
  if (s.app->Initialize(std::string()) != Ipopt::Solve_Succeeded)
    throw DesignError("Ipopt: initialisation failed");
  s.set_start_options(true);
  // First solve: declares the structure and lets MUMPS analyse it before the loop starts. Not from the exact
  // optimum (rest at the target): there Ipopt stops on a tiny step instead of converging.
  SolveRequest first;
  first.x0 = Eigen::Vector2d(0.05, 0.0);
  s.problem->set_request(first);
  s.problem->prepare_start(false);
  s.problem->set_cpu_budget(1e9);
  const auto status = s.run(true);
  // What this solve must show is that the problem is well defined; running out of iterations (a tiny
  // max_iter) is a limit, not a defect.
  const bool defined = status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level ||
                       status == Ipopt::Maximum_Iterations_Exceeded ||
                       status == Ipopt::Search_Direction_Becomes_Too_Small;
  if (!defined) {
    throw DesignError("Ipopt: the first solve failed with status " +
                      std::to_string(static_cast<int>(status)) + " (the problem is not well defined)");
  }
}

MpcSolver::~MpcSolver() {
  if (!impl_) return;
  const auto lock = lock_if_mumps(kkt_solver_for(impl_->params));
  impl_->app = nullptr;
  impl_->tnlp = nullptr;
  impl_->problem = nullptr;
}

SolveOutcome MpcSolver::solve(const SolveRequest& request) {
  Impl& s = *impl_;
  const auto lock = lock_if_mumps(kkt_solver_for(s.params));
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = thread_cpu_seconds();
  SolveOutcome out;
  if (s.forget) {
    s.problem->forget_solution();
    s.forget = false;
  }
  s.problem->set_request(request);
  out.warm = s.problem->prepare_start(s.params.warm_start) == MpcProblem::Start::shifted;
  s.set_start_options(true);
  s.problem->set_cpu_budget(request.cpu_budget ? s.params.solve_budget_s() : 1e9);
  Ipopt::ApplicationReturnStatus status = Ipopt::Internal_Error;
  {
    const CachedRusage timers(s.params.cached_ipopt_timers);
    status = s.run(false);
  }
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

void MpcSolver::forget_warm_start() {
  impl_->forget = true;
}

void MpcSolver::inputs(std::span<double> u) const {
  impl_->problem->inputs(u);
}
void MpcSolver::states(std::span<double> x) const {
  impl_->problem->states(x);
}
double MpcSolver::max_slack() const {
  return impl_->problem->max_slack();
}
int MpcSolver::variables() const {
  return impl_->problem->variables();
}
int MpcSolver::constraints() const {
  return impl_->problem->constraints();
}
const MpcProblem& MpcSolver::problem() const {
  return *impl_->problem;
}

}  // namespace aero2::ctl
