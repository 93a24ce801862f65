#include "aero2/eval/preview_limit.hpp"

#include <Eigen/Dense>
#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <stdexcept>

#include "aero2/controllers/mumps_lock.hpp"
#include "aero2/controllers/preview_plan.hpp"

namespace aero2::eval {

namespace {

constexpr double kDeg = 180.0 / std::numbers::pi;

sim::PlantParams design_plant(const sim::PlantParams& plant, double voltage_limit) {
  sim::PlantParams p = plant;
  p.noise_std_rad = 0.0;
  p.voltage_limit = std::min(p.voltage_limit, voltage_limit);
  return p;
}

// Exact zero-order-hold discretisation of x' = A x + B v + c over h: the exponential of the augmented
// matrix [[A, B, c], [0, 0, 0], [0, 0, 0]]·h by its Taylor series (‖A·h‖ ≪ 1 for the steps used here).
struct Discrete {
  Eigen::Matrix2d a;
  Eigen::Vector2d b;
  Eigen::Vector2d c;
};

Discrete discretise(const sim::PlantParams& p, double h) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Zero();
  m(0, 1) = 1.0;
  m(1, 0) = -p.model.gravity;
  m(1, 1) = -p.model.damping;
  m(1, 2) = p.model.input_gain;
  m(1, 3) = p.imbalance;
  m *= h;
  Eigen::Matrix4d e = Eigen::Matrix4d::Identity();
  Eigen::Matrix4d term = Eigen::Matrix4d::Identity();
  for (int i = 1; i < 30; ++i) {
    term = term * m / static_cast<double>(i);
    e += term;
  }
  return {e.topLeftCorner<2, 2>(), e.block<2, 1>(0, 2), e.block<2, 1>(0, 3)};
}

// The LP: per node k = 0 … N variables [θ, ω, v, e⁺, e⁻] (v held over [t_k, t_{k+1}); v_N unused but kept
// for a uniform layout), x_{k+1} = A_d x_k + B_d v_k + c_d, θ_k − r_k = e⁺_k − e⁻_k, minimise the trapezoid
// mean of e⁺ + e⁻ in degrees.
class LinearTnlp final : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;
  static constexpr int kVars = 5;

  LinearTnlp(const std::vector<double>& r, const Discrete& d, double v_max, double start)
      : r_(r), d_(d), v_max_(v_max), start_(start), nodes_(static_cast<Index>(r.size())) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& style) override {
    n = kVars * nodes_;
    m = 2 * (nodes_ - 1) + nodes_;
    nnz_jac_g = 8 * (nodes_ - 1) + 3 * nodes_;
    nnz_h_lag = 0;
    style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Index, Number* x_l, Number* x_u, Index m, Number* g_l, Number* g_u) override {
    for (Index k = 0; k < nodes_; ++k) {
      Number* lo = x_l + kVars * k;
      Number* hi = x_u + kVars * k;
      lo[0] = lo[1] = -1e19;
      hi[0] = hi[1] = 1e19;
      lo[2] = -v_max_;
      hi[2] = v_max_;
      lo[3] = lo[4] = 0.0;
      hi[3] = hi[4] = 1e19;
    }
    x_l[0] = x_u[0] = start_;
    x_l[1] = x_u[1] = 0.0;
    for (Index i = 0; i < m; ++i) g_l[i] = g_u[i] = 0.0;
    return true;
  }
  bool get_starting_point(Index, bool, Number* x, bool, Number*, Number*, Index, bool, Number*) override {
    for (Index k = 0; k < nodes_; ++k) {
      Number* xk = x + kVars * k;
      xk[0] = k == 0 ? start_ : r_[static_cast<std::size_t>(k)];
      xk[1] = 0.0;
      xk[2] = 0.0;
      const double e = xk[0] - r_[static_cast<std::size_t>(k)];
      xk[3] = std::max(e, 0.0) + 1e-3;
      xk[4] = std::max(-e, 0.0) + 1e-3;
    }
    return true;
  }
  bool eval_f(Index, const Number* x, bool, Number& f) override {
    f = 0.0;
    for (Index k = 0; k < nodes_; ++k) f += weight(k) * (x[kVars * k + 3] + x[kVars * k + 4]);
    return true;
  }
  bool eval_grad_f(Index n, const Number*, bool, Number* g) override {
    std::fill(g, g + n, 0.0);
    for (Index k = 0; k < nodes_; ++k) g[kVars * k + 3] = g[kVars * k + 4] = weight(k);
    return true;
  }
  bool eval_g(Index, const Number* x, bool, Index, Number* g) override {
    for (Index k = 0; k + 1 < nodes_; ++k) {
      const Number* a = x + kVars * k;
      const Number* b = x + kVars * (k + 1);
      for (int i = 0; i < 2; ++i) {
        g[2 * k + i] = b[i] - (d_.a(i, 0) * a[0] + d_.a(i, 1) * a[1] + d_.b(i) * a[2] + d_.c(i));
      }
    }
    const Index e0 = 2 * (nodes_ - 1);
    for (Index k = 0; k < nodes_; ++k) {
      const Number* a = x + kVars * k;
      g[e0 + k] = a[0] - r_[static_cast<std::size_t>(k)] - a[3] + a[4];
    }
    return true;
  }
  bool eval_jac_g(Index, const Number*, bool, Index, Index, Index* irow, Index* jcol, Number* v) override {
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
      for (int i = 0; i < 2; ++i) {
        put(2 * k + i, b + i, 1.0);
        put(2 * k + i, a, -d_.a(i, 0));
        put(2 * k + i, a + 1, -d_.a(i, 1));
        put(2 * k + i, a + 2, -d_.b(i));
      }
    }
    const Index e0 = 2 * (nodes_ - 1);
    for (Index k = 0; k < nodes_; ++k) {
      put(e0 + k, kVars * k, 1.0);
      put(e0 + k, kVars * k + 3, -1.0);
      put(e0 + k, kVars * k + 4, 1.0);
    }
    return true;
  }
  bool eval_h(Index, const Number*, bool, Number, Index, const Number*, bool, Index, Index*, Index*,
              Number*) override {
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number*, const Number*, Index,
                         const Number*, const Number*, Number, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    solution.assign(x, x + n);
  }
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number,
                             Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    return true;
  }

  std::vector<double> solution;
  int iterations = 0;

 private:
  double weight(Index k) const {
    const double w = (k == 0 || k + 1 == nodes_) ? 0.5 : 1.0;
    return w * kDeg / static_cast<double>(nodes_ - 1);
  }

  const std::vector<double>& r_;
  Discrete d_;
  double v_max_;
  double start_;
  Index nodes_;
};

void check_profile(const rt::ReferenceProfile& profile) {
  if (!(profile.duration_s() > 0.0)) throw std::invalid_argument("preview limit: empty profile");
}

}  // namespace

std::vector<double> sample_reference(const rt::ReferenceProfile& profile, double step_s) {
  if (!(step_s > 0.0)) throw std::invalid_argument("preview limit: the step must be > 0");
  const auto n = static_cast<std::size_t>(std::llround(profile.duration_s() / step_s));
  std::vector<double> r(n + 1);
  for (std::size_t k = 0; k <= n; ++k) r[k] = profile.value_at(static_cast<double>(k) * step_s);
  return r;
}

double replay_mean_abs_error(const sim::PlantParams& plant, double voltage_limit,
                             const rt::ReferenceProfile& profile, const std::vector<double>& voltage,
                             double node_step_s, bool piecewise_constant, double replay_step_s) {
  sim::PlantParams p = design_plant(plant, voltage_limit);
  p.max_substep_s = replay_step_s;
  sim::SimPlant sim(p);
  sim.reset({profile.value_at(0.0), 0.0});
  const double total = profile.duration_s();
  const auto steps = static_cast<std::size_t>(std::llround(total / replay_step_s));
  const double h = total / static_cast<double>(steps);
  const auto u_at = [&](double t) {
    const double s = t / node_step_s;
    const auto k = std::min(static_cast<std::size_t>(std::max(s, 0.0)), voltage.size() - 1);
    if (piecewise_constant || k + 1 >= voltage.size()) return voltage[k];
    const double f = s - static_cast<double>(k);
    return voltage[k] + f * (voltage[k + 1] - voltage[k]);
  };
  double sum = 0.0;
  double prev = std::abs(sim.state().pitch_rad - profile.value_at(0.0));
  for (std::size_t i = 0; i < steps; ++i) {
    const double t = static_cast<double>(i) * h;
    sim.advance(u_at(t + 0.5 * h), h);
    const double now = std::abs(sim.state().pitch_rad - profile.value_at(t + h));
    sum += 0.5 * (prev + now) * h;
    prev = now;
  }
  return sum / total;
}

PreviewLimit preview_limit(const sim::PlantParams& plant, double voltage_limit,
                           const rt::ReferenceProfile& profile, const PreviewLimitOptions& options) {
  check_profile(profile);
  const sim::PlantParams p = design_plant(plant, voltage_limit);
  ctl::PreviewProblem problem;
  problem.plant = p;
  problem.voltage_limit = p.voltage_limit;
  problem.step_s = options.step_s;
  problem.reference_rad = sample_reference(profile, options.step_s);
  problem.start_pitch_rad = problem.reference_rad.front();
  problem.min_pitch_rad = p.stop_min_rad;
  problem.max_pitch_rad = p.stop_max_rad;
  // The node spacing may differ from step_s by the rounding of the duration.
  problem.step_s = profile.duration_s() / static_cast<double>(problem.reference_rad.size() - 1);
  const ctl::PreviewPlan plan = ctl::plan_preview(problem);

  PreviewLimit out;
  out.duration_s = profile.duration_s();
  out.mean_abs_error_rad = plan.mean_abs_error_rad;
  out.converged = plan.converged;
  out.status = plan.status;
  out.iterations = plan.iterations;
  out.solve_s = plan.solve_s;
  out.solve_cpu_s = plan.solve_cpu_s;
  out.pitch_rad = plan.pitch_rad;
  out.voltage = plan.voltage;
  if (!plan.voltage.empty()) {
    out.replay_mean_abs_error_rad = replay_mean_abs_error(p, p.voltage_limit, profile, plan.voltage,
                                                          problem.step_s, false, options.replay_step_s);
  }
  return out;
}

PreviewLimit linear_preview_limit(const sim::PlantParams& plant, double voltage_limit,
                                  const rt::ReferenceProfile& profile, const PreviewLimitOptions& options) {
  check_profile(profile);
  const sim::PlantParams p = design_plant(plant, voltage_limit);
  const std::vector<double> r = sample_reference(profile, options.step_s);
  const double h = profile.duration_s() / static_cast<double>(r.size() - 1);
  const double scale = p.delivered_voltage_scale > 0.0 ? p.delivered_voltage_scale : 1.0;
  const double v_max = scale * p.voltage_limit - std::max(p.dead_zone_v, 0.0);
  if (!(v_max > 0.0))
    throw std::invalid_argument("preview limit: the voltage limit is not above the dead zone");

  Ipopt::SmartPtr<LinearTnlp> tnlp = new LinearTnlp(r, discretise(p, h), v_max, r.front());
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = new Ipopt::IpoptApplication(false);
  auto opts = app->Options();
  opts->SetIntegerValue("print_level", 0);
  opts->SetStringValue("sb", "yes");
  opts->SetStringValue("linear_solver", "mumps");
  opts->SetNumericValue("tol", 1e-8);
  opts->SetIntegerValue("max_iter", 3000);
  opts->SetStringValue("mu_strategy", "adaptive");
  opts->SetStringValue("jac_c_constant", "yes");
  opts->SetStringValue("grad_f_constant", "yes");
  opts->SetStringValue("hessian_constant", "yes");
  opts->SetIntegerValue("mumps_scaling", 0);
  opts->SetIntegerValue("mumps_permuting_scaling", 0);
  opts->SetStringValue("mehrotra_algorithm", "yes");  // Ipopt's predictor-corrector for LPs and QPs

  PreviewLimit out;
  out.duration_s = profile.duration_s();
  const auto start = std::chrono::steady_clock::now();
  const double cpu_start = ctl::thread_cpu_s();
  Ipopt::ApplicationReturnStatus status{};
  {
    const std::lock_guard lock(ctl::mumps_mutex());
    if (app->Initialize(std::string()) != Ipopt::Solve_Succeeded) {
      throw std::runtime_error("preview limit: Ipopt's initialisation failed");
    }
    Ipopt::SmartPtr<Ipopt::TNLP> base = GetRawPtr(tnlp);
    status = app->OptimizeTNLP(base);
  }
  out.solve_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  out.solve_cpu_s = ctl::thread_cpu_s() - cpu_start;
  out.converged = status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level;
  out.status =
      out.converged ? "solved" : "failed (Ipopt status " + std::to_string(static_cast<int>(status)) + ")";
  out.iterations = tnlp->iterations;
  if (tnlp->solution.size() != LinearTnlp::kVars * r.size()) return out;
  double sum = 0.0;
  for (std::size_t k = 0; k < r.size(); ++k) {
    const double* xk = tnlp->solution.data() + LinearTnlp::kVars * k;
    out.pitch_rad.push_back(xk[0]);
    out.voltage.push_back(std::clamp(ctl::commanded_voltage(p, std::clamp(xk[2], -v_max, v_max)),
                                     -p.voltage_limit, p.voltage_limit));
    const double w = (k == 0 || k + 1 == r.size()) ? 0.5 : 1.0;
    sum += w * std::abs(xk[0] - r[k]);
  }
  out.mean_abs_error_rad = sum / static_cast<double>(r.size() - 1);
  out.replay_mean_abs_error_rad =
      replay_mean_abs_error(p, p.voltage_limit, profile, out.voltage, h, true, options.replay_step_s);
  return out;
}

}  // namespace aero2::eval
