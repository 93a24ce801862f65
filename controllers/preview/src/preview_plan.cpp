#include "aero2/controllers/preview_plan.hpp"

#include <time.h>

#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "aero2/controllers/mumps_lock.hpp"

namespace aero2::ctl {

namespace {

constexpr double kDeg = 180.0 / std::numbers::pi;
// Variables per node, interleaved so that the KKT matrix is banded: [θ, ω, v, e⁺, e⁻].
constexpr int kVars = 5;
constexpr int kTh = 0;
constexpr int kOm = 1;
constexpr int kV = 2;
constexpr int kEp = 3;
constexpr int kEm = 4;

struct Model {
  double gravity = 0.0;
  double damping = 0.0;
  double gain = 0.0;  // input_gain
  double imbalance = 0.0;
  double f(double th, double om, double v) const {
    return -damping * om - gravity * std::sin(th) + gain * v + imbalance;
  }
};

class PreviewTnlp final : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  PreviewTnlp(const PreviewProblem& p, const Model& m, double v_max)
      : p_(p), m_(m), v_max_(v_max), nodes_(static_cast<Index>(p.reference_rad.size())) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& style) override {
    n = kVars * nodes_;
    m = 2 * (nodes_ - 1) + nodes_;
    nnz_jac_g = (4 + 6) * (nodes_ - 1) + 3 * nodes_;
    nnz_h_lag = nodes_;  // ∂²/∂θ_k² of the rate constraints (sin θ), diagonal
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override {
    for (Index k = 0; k < nodes_; ++k) {
      Number* lo = x_l + kVars * k;
      Number* hi = x_u + kVars * k;
      lo[kTh] = p_.min_pitch_rad;
      hi[kTh] = p_.max_pitch_rad;
      lo[kOm] = -1e19;
      hi[kOm] = 1e19;
      lo[kV] = -v_max_;
      hi[kV] = v_max_;
      lo[kEp] = 0.0;
      hi[kEp] = 1e19;
      lo[kEm] = 0.0;
      hi[kEm] = 1e19;
    }
    // From rest at the start pitch.
    x_l[kTh] = x_u[kTh] = p_.start_pitch_rad;
    x_l[kOm] = x_u[kOm] = 0.0;
    (void)n;
    for (Index i = 0; i < m; ++i) g_l[i] = g_u[i] = 0.0;
    return true;
  }

  bool get_starting_point(Index, bool, Number* x, bool, Number*, Number*, Index, bool, Number*) override {
    // θ on the reference (clipped to the envelope), ω its slope, v what holds that trajectory (clipped), the
    // slacks at the resulting error plus a small margin inside their bounds.
    const double h = p_.step_s;
    for (Index k = 0; k < nodes_; ++k) {
      const auto kk = static_cast<std::size_t>(k);
      Number* xk = x + kVars * k;
      const double r = p_.reference_rad[kk];
      const double th = k == 0 ? p_.start_pitch_rad : std::clamp(r, p_.min_pitch_rad, p_.max_pitch_rad);
      const double r1 = p_.reference_rad[std::min(kk + 1, p_.reference_rad.size() - 1)];
      const double om = k == 0 ? 0.0 : std::clamp((r1 - r) / h, -5.0, 5.0);
      xk[kTh] = th;
      xk[kOm] = om;
      xk[kV] =
          std::clamp((m_.gravity * std::sin(th) + m_.damping * om - m_.imbalance) / m_.gain, -v_max_, v_max_);
      const double e = th - r;
      xk[kEp] = std::max(e, 0.0) + 1e-3;
      xk[kEm] = std::max(-e, 0.0) + 1e-3;
    }
    return true;
  }

  // Objective in degrees (Ipopt's tolerance then means something at the scale of the results).
  bool eval_f(Index, const Number* x, bool, Number& f) override {
    f = 0.0;
    for (Index k = 0; k < nodes_; ++k) f += weight(k) * (x[kVars * k + kEp] + x[kVars * k + kEm]);
    return true;
  }

  bool eval_grad_f(Index n, const Number*, bool, Number* g) override {
    std::fill(g, g + n, 0.0);
    for (Index k = 0; k < nodes_; ++k) {
      g[kVars * k + kEp] = weight(k);
      g[kVars * k + kEm] = weight(k);
    }
    return true;
  }

  bool eval_g(Index, const Number* x, bool, Index, Number* g) override {
    const double h = p_.step_s;
    for (Index k = 0; k + 1 < nodes_; ++k) {
      const Number* a = x + kVars * k;
      const Number* b = x + kVars * (k + 1);
      g[2 * k] = b[kTh] - a[kTh] - 0.5 * h * (a[kOm] + b[kOm]);
      g[2 * k + 1] = b[kOm] - a[kOm] - 0.5 * h * (m_.f(a[kTh], a[kOm], a[kV]) + m_.f(b[kTh], b[kOm], b[kV]));
    }
    const Index e0 = 2 * (nodes_ - 1);
    for (Index k = 0; k < nodes_; ++k) {
      const Number* a = x + kVars * k;
      g[e0 + k] = a[kTh] - p_.reference_rad[static_cast<std::size_t>(k)] - a[kEp] + a[kEm];
    }
    return true;
  }

  bool eval_jac_g(Index, const Number* x, bool, Index, Index, Index* irow, Index* jcol, Number* v) override {
    const double h = p_.step_s;
    Index idx = 0;
    const auto put = [&](Index row, Index col, double value) {
      if (v == nullptr) {
        irow[idx] = row;
        jcol[idx] = col;
      } else {
        v[idx] = value;
      }
      ++idx;
    };
    for (Index k = 0; k + 1 < nodes_; ++k) {
      const Index a = kVars * k;
      const Index b = kVars * (k + 1);
      const double th_a = x != nullptr ? x[a + kTh] : 0.0;
      const double th_b = x != nullptr ? x[b + kTh] : 0.0;
      put(2 * k, a + kTh, -1.0);
      put(2 * k, b + kTh, 1.0);
      put(2 * k, a + kOm, -0.5 * h);
      put(2 * k, b + kOm, -0.5 * h);
      // ∂f/∂θ = −g·cos θ, ∂f/∂ω = −damping, ∂f/∂v = gain.
      put(2 * k + 1, a + kTh, 0.5 * h * m_.gravity * std::cos(th_a));
      put(2 * k + 1, b + kTh, 0.5 * h * m_.gravity * std::cos(th_b));
      put(2 * k + 1, a + kOm, -1.0 + 0.5 * h * m_.damping);
      put(2 * k + 1, b + kOm, 1.0 + 0.5 * h * m_.damping);
      put(2 * k + 1, a + kV, -0.5 * h * m_.gain);
      put(2 * k + 1, b + kV, -0.5 * h * m_.gain);
    }
    const Index e0 = 2 * (nodes_ - 1);
    for (Index k = 0; k < nodes_; ++k) {
      put(e0 + k, kVars * k + kTh, 1.0);
      put(e0 + k, kVars * k + kEp, -1.0);
      put(e0 + k, kVars * k + kEm, 1.0);
    }
    return true;
  }

  bool eval_h(Index, const Number* x, bool, Number, Index, const Number* lambda, bool, Index, Index* irow,
              Index* jcol, Number* values) override {
    // The rate constraint of interval k holds −h/2·(f_k + f_{k+1}); ∂²f/∂θ² = g·sin θ, so θ_k collects
    // −h/2·g·sin θ_k from intervals k − 1 and k.
    const double h = p_.step_s;
    for (Index k = 0; k < nodes_; ++k) {
      if (values == nullptr) {
        irow[k] = jcol[k] = kVars * k + kTh;
        continue;
      }
      double l = 0.0;
      if (k > 0) l += lambda[2 * (k - 1) + 1];
      if (k + 1 < nodes_) l += lambda[2 * k + 1];
      values[k] = -0.5 * h * m_.gravity * std::sin(x[kVars * k + kTh]) * l;
    }
    return true;
  }

  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number*, const Number*, Index,
                         const Number*, const Number*, Number obj, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    solution.assign(x, x + n);
    objective = obj;
  }

  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number,
                             Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    return true;
  }

  std::vector<double> solution;
  double objective = 0.0;
  int iterations = 0;

 private:
  // Trapezoid weights of the mean |e| in degrees: (h/T)·w_k·kDeg, w = ½ at both ends.
  double weight(Index k) const {
    const double w = (k == 0 || k + 1 == nodes_) ? 0.5 : 1.0;
    return w * kDeg / static_cast<double>(nodes_ - 1);
  }

  const PreviewProblem& p_;
  Model m_;
  double v_max_;
  Index nodes_;
};

}  // namespace

double thread_cpu_s() noexcept {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double commanded_voltage(const sim::PlantParams& plant, double effective_voltage) noexcept {
  if (effective_voltage == 0.0) return 0.0;
  const double scale = plant.delivered_voltage_scale > 0.0 ? plant.delivered_voltage_scale : 1.0;
  const double mag = (std::abs(effective_voltage) + std::max(plant.dead_zone_v, 0.0)) / scale;
  return std::copysign(mag, effective_voltage);
}

PreviewPlan plan_preview(const PreviewProblem& problem) {
  if (problem.reference_rad.size() < 2) throw std::invalid_argument("preview: needs at least two samples");
  if (!(problem.step_s > 0.0)) throw std::invalid_argument("preview: the step must be > 0");
  for (double r : problem.reference_rad) {
    if (!std::isfinite(r)) throw std::invalid_argument("preview: a reference sample is not finite");
  }
  const sim::PlantParams& pp = problem.plant;
  const double u_max = std::min(problem.voltage_limit, pp.voltage_limit);
  const double scale = pp.delivered_voltage_scale > 0.0 ? pp.delivered_voltage_scale : 1.0;
  const double v_max = scale * u_max - std::max(pp.dead_zone_v, 0.0);
  if (!(v_max > 0.0)) throw std::invalid_argument("preview: the voltage limit is not above the dead zone");
  const Model model{pp.model.gravity, pp.model.damping, pp.model.input_gain, pp.imbalance};

  Ipopt::SmartPtr<PreviewTnlp> tnlp = new PreviewTnlp(problem, model, v_max);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = new Ipopt::IpoptApplication(false);
  auto opts = app->Options();
  opts->SetIntegerValue("print_level", 0);
  opts->SetStringValue("sb", "yes");
  opts->SetStringValue("linear_solver", "mumps");
  opts->SetNumericValue("tol", problem.tolerance);
  opts->SetNumericValue("acceptable_tol", 1e-5);
  opts->SetIntegerValue("max_iter", problem.max_iterations);
  opts->SetStringValue("mu_strategy", "adaptive");
  // The constraints are linear but for sin θ: the Jacobian changes, the objective is linear.
  opts->SetStringValue("grad_f_constant", "yes");
  // The KKT system is well scaled (every variable of order 1 rad, rad/s or V·gain): MUMPS's own scaling and
  // permutation cost 40 % of the solve (paper's 80 s: 3.8 → 2.3 s CPU) and change neither the iterations
  // nor the optimum.
  opts->SetIntegerValue("mumps_scaling", 0);
  opts->SetIntegerValue("mumps_permuting_scaling", 0);

  PreviewPlan plan;
  plan.step_s = problem.step_s;
  const auto start = std::chrono::steady_clock::now();
  const double cpu_start = thread_cpu_s();
  Ipopt::ApplicationReturnStatus status{};
  {
    const std::lock_guard lock(mumps_mutex());
    if (app->Initialize(std::string()) != Ipopt::Solve_Succeeded) {
      throw std::runtime_error("preview: Ipopt's initialisation failed");
    }
    Ipopt::SmartPtr<Ipopt::TNLP> base = GetRawPtr(tnlp);
    status = app->OptimizeTNLP(base);
  }
  plan.solve_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  plan.solve_cpu_s = thread_cpu_s() - cpu_start;
  switch (status) {
    case Ipopt::Solve_Succeeded:
      plan.status = "solved";
      break;
    case Ipopt::Solved_To_Acceptable_Level:
      plan.status = "acceptable";
      break;
    case Ipopt::Maximum_Iterations_Exceeded:
      plan.status = "iteration limit";
      break;
    default:
      plan.status = "failed (Ipopt status " + std::to_string(static_cast<int>(status)) + ")";
  }
  plan.converged = status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level;
  plan.iterations = tnlp->iterations;
  const std::size_t nodes = problem.reference_rad.size();
  if (tnlp->solution.size() != kVars * nodes) {
    plan.converged = false;
    return plan;
  }
  plan.pitch_rad.resize(nodes);
  plan.rate_rad_s.resize(nodes);
  plan.voltage.resize(nodes);
  double sum = 0.0;
  for (std::size_t k = 0; k < nodes; ++k) {
    const double* xk = tnlp->solution.data() + kVars * k;
    plan.pitch_rad[k] = xk[kTh];
    plan.rate_rad_s[k] = xk[kOm];
    plan.voltage[k] = std::clamp(commanded_voltage(pp, std::clamp(xk[kV], -v_max, v_max)), -u_max, u_max);
    const double w = (k == 0 || k + 1 == nodes) ? 0.5 : 1.0;
    sum += w * std::abs(xk[kTh] - problem.reference_rad[k]);
  }
  plan.mean_abs_error_rad = sum / static_cast<double>(nodes - 1);
  return plan;
}

}  // namespace aero2::ctl
