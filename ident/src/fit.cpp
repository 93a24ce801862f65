#include "aero2/ident/fit.hpp"

#include <Eigen/Dense>
#include <IpIpoptApplication.hpp>
#include <IpTNLP.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>

#include "aero2/controllers/dense_kkt_solver.hpp"

namespace aero2::ident {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kShared = kParamCount;  // the model's parameters; then θ, ω at the start of each series

// The resolution each parameter needs for the controllers and the simulated bench; a 1σ above it reports
// the parameter as "not determined" (relative for the three model coefficients, absolute for the extras).
constexpr std::array<double, kParamCount> kResolution = {0.2, 0.25, 0.2, 0.05, 0.2, 0.2, 0.0087};
constexpr std::array<bool, kParamCount> kRelative = {true, true, true, false, false, false, false};
// Bounds: physically possible values (positive coefficients, dead-zone within the plan's first level).
constexpr std::array<double, kParamCount> kLower = {1e-3, 0.0, 1e-4, -2.0, 0.0, -0.9, -0.35};
constexpr std::array<double, kParamCount> kUpper = {50.0, 10.0, 10.0, 2.0, 5.0, 5.0, 0.35};

bool switched_on(const Extras& e, int p) {
  switch (p) {
    case kImbalance:
      return e.imbalance;
    case kDeadZone:
      return e.dead_zone;
    case kCurvature:
      return e.thrust_curvature;
    case kEncoderOffset:
      return e.encoder_offset;
    default:
      return true;
  }
}

// Thrust map T(u) and its derivatives with respect to the dead-zone and the curvature.
struct Thrust {
  double value, d_dz, d_beta;
};
Thrust thrust(double u, double dz, double beta) {
  const double a = std::abs(u);
  const double v = a - dz;
  if (v <= 0.0) return {0.0, 0.0, 0.0};
  const double s = u > 0.0 ? 1.0 : -1.0;
  return {s * (v + beta * v * v / kThrustCurvatureRefV), -s * (1.0 + 2.0 * beta * v / kThrustCurvatureRefV),
          s * v * v / kThrustCurvatureRefV};
}

// The simulation of one series with forward sensitivities: state (θ, ω) and ∂(θ, ω)/∂q for the shared
// parameters q (kShared of them) and the series' initial state (2), integrated together by RK4 over each
// base tick (the voltage held, as the loop holds it).
constexpr int kSens = kShared + 2;
struct SimState {
  double th, om;
  std::array<double, kSens> s_th, s_om;
};

struct Model {
  std::array<double, kParamCount> p{};
};

void derivative(const Model& m, const SimState& x, double u, SimState& dx) {
  const auto& p = m.p;
  const Thrust t = thrust(u, p[kDeadZone], p[kCurvature]);
  const double c = p[kInputGain];
  dx.th = x.om;
  dx.om = -p[kDampingCoef] * x.om - p[kGravityCoef] * std::sin(x.th) + c * t.value + p[kImbalance];
  const double f_th = -p[kGravityCoef] * std::cos(x.th);
  const double f_om = -p[kDampingCoef];
  std::array<double, kSens> f_q{};
  f_q[kGravityCoef] = -std::sin(x.th);
  f_q[kDampingCoef] = -x.om;
  f_q[kInputGain] = t.value;
  f_q[kImbalance] = 1.0;
  f_q[kDeadZone] = c * t.d_dz;
  f_q[kCurvature] = c * t.d_beta;
  for (int i = 0; i < kSens; ++i) {
    dx.s_th[i] = x.s_om[i];
    dx.s_om[i] = f_th * x.s_th[i] + f_om * x.s_om[i] + f_q[i];
  }
}

void axpy(SimState& out, const SimState& x, double h, const SimState& d) {
  out.th = x.th + h * d.th;
  out.om = x.om + h * d.om;
  for (int i = 0; i < kSens; ++i) {
    out.s_th[i] = x.s_th[i] + h * d.s_th[i];
    out.s_om[i] = x.s_om[i] + h * d.s_om[i];
  }
}

void rk4(const Model& m, SimState& x, double u, double h) {
  SimState k1, k2, k3, k4, y;
  derivative(m, x, u, k1);
  axpy(y, x, 0.5 * h, k1);
  derivative(m, y, u, k2);
  axpy(y, x, 0.5 * h, k2);
  derivative(m, y, u, k3);
  axpy(y, x, h, k3);
  derivative(m, y, u, k4);
  x.th += h / 6.0 * (k1.th + 2.0 * k2.th + 2.0 * k3.th + k4.th);
  x.om += h / 6.0 * (k1.om + 2.0 * k2.om + 2.0 * k3.om + k4.om);
  for (int i = 0; i < kSens; ++i) {
    x.s_th[i] += h / 6.0 * (k1.s_th[i] + 2.0 * k2.s_th[i] + 2.0 * k3.s_th[i] + k4.s_th[i]);
    x.s_om[i] += h / 6.0 * (k1.s_om[i] + 2.0 * k2.s_om[i] + 2.0 * k3.s_om[i] + k4.s_om[i]);
  }
}

SimState start_state(double th0, double om0) {
  SimState x{};
  x.th = th0;
  x.om = om0;
  x.s_th[kShared] = 1.0;      // ∂θ(0)/∂θ_init
  x.s_om[kShared + 1] = 1.0;  // ∂ω(0)/∂ω_init
  return x;
}

// The measured series with their rate estimates and the fit/validation split.
struct Prepared {
  double h = 0.002;
  std::vector<double> th, om, th_smooth, u;
  std::vector<bool> validation;
};

void local_line(const std::vector<double>& y, double h, int half, std::vector<double>& slope,
                std::vector<double>& value) {
  const auto n = static_cast<int>(y.size());
  slope.assign(y.size(), 0.0);
  value.assign(y.size(), 0.0);
  for (int k = 0; k < n; ++k) {
    const int lo = std::max(0, k - half);
    const int hi = std::min(n - 1, k + half);
    double sj = 0.0, sy = 0.0;
    for (int j = lo; j <= hi; ++j) {
      sj += j - k;
      sy += y[static_cast<std::size_t>(j)];
    }
    const double cnt = hi - lo + 1;
    const double jm = sj / cnt, ym = sy / cnt;
    double sjj = 0.0, sjy = 0.0;
    for (int j = lo; j <= hi; ++j) {
      const double dj = (j - k) - jm;
      sjj += dj * dj;
      sjy += dj * (y[static_cast<std::size_t>(j)] - ym);
    }
    const double b = sjj > 0.0 ? sjy / sjj : 0.0;
    slope[static_cast<std::size_t>(k)] = b / h;
    value[static_cast<std::size_t>(k)] = ym - b * jm;  // the line at j = k
  }
}

double smooth_abs(double r, double eps, double& d1, double& d2) {
  const double q = std::sqrt(r * r + eps * eps);
  d1 = r / q;
  d2 = eps * eps / (q * q * q);
  return q - eps;
}

// The objective over all series: value, gradient and Gauss–Newton Hessian in the full parameter space
// (shared + 2 per series), accumulated over the fit samples.
struct Evaluation {
  double f = 0.0;
  Eigen::VectorXd g;
  Eigen::MatrixXd h;
};

class Problem {
 public:
  Problem(const std::vector<Prepared>& data, const FitOptions& o) : data_(data), o_(o) {
    for (int p = 0; p < kParamCount; ++p) {
      if (switched_on(o.extras, p)) free_.push_back(p);
    }
    for (std::size_t s = 0; s < data.size(); ++s) {
      free_.push_back(kShared + 2 * static_cast<int>(s));
      free_.push_back(kShared + 2 * static_cast<int>(s) + 1);
    }
  }
  int full_size() const { return kShared + 2 * static_cast<int>(data_.size()); }
  const std::vector<int>& free() const { return free_; }

  // Evaluates at the full parameter vector q. With `traces`, also records the simulated outputs.
  Evaluation evaluate(const Eigen::VectorXd& q, std::vector<Trace>* traces = nullptr) const {
    Evaluation e;
    const int nf = full_size();
    e.g = Eigen::VectorXd::Zero(nf);
    e.h = Eigen::MatrixXd::Zero(nf, nf);
    Model m;
    for (int p = 0; p < kParamCount; ++p) m.p[static_cast<std::size_t>(p)] = q[p];
    const double eps = o_.smoothing_rad;
    Eigen::VectorXd j_th(nf), j_om(nf);
    for (std::size_t s = 0; s < data_.size(); ++s) {
      const auto& d = data_[s];
      const int i0 = kShared + 2 * static_cast<int>(s);
      SimState x = start_state(q[i0], q[i0 + 1]);
      Trace* tr = traces ? &(*traces)[s] : nullptr;
      for (std::size_t k = 0; k < d.th.size(); ++k) {
        const double th_sim = x.th - q[kEncoderOffset];
        if (tr) {
          tr->pitch_sim.push_back(th_sim);
          tr->rate_sim.push_back(x.om);
        }
        if (!d.validation[k]) {
          const double r_th = d.th[k] - th_sim;
          const double r_om = d.om[k] - x.om;
          double a1, a2, b1, b2;
          e.f += smooth_abs(r_th, eps, a1, a2) + smooth_abs(r_om, eps, b1, b2);
          // ∂r/∂q = −∂(sim)/∂q; the full vector: shared parameters, then this series' two initial states.
          j_th.setZero();
          j_om.setZero();
          for (int i = 0; i < kShared; ++i) {
            j_th[i] = -x.s_th[static_cast<std::size_t>(i)];
            j_om[i] = -x.s_om[static_cast<std::size_t>(i)];
          }
          j_th[kEncoderOffset] += 1.0;
          j_th[i0] = -x.s_th[kShared];
          j_th[i0 + 1] = -x.s_th[kShared + 1];
          j_om[i0] = -x.s_om[kShared];
          j_om[i0 + 1] = -x.s_om[kShared + 1];
          e.g += a1 * j_th + b1 * j_om;
          e.h.selfadjointView<Eigen::Lower>().rankUpdate(j_th, a2);
          e.h.selfadjointView<Eigen::Lower>().rankUpdate(j_om, b2);
        }
        if (k + 1 < d.th.size()) rk4(m, x, d.u[k], d.h);
      }
    }
    const Eigen::MatrixXd full_h = e.h.selfadjointView<Eigen::Lower>();
    e.h = full_h;
    return e;
  }

 private:
  const std::vector<Prepared>& data_;
  const FitOptions& o_;
  std::vector<int> free_;
};

// Ipopt's view: the free parameters, scaled by their start values (every variable of order 1).
class Tnlp : public Ipopt::TNLP {
 public:
  using Index = Ipopt::Index;
  using Number = Ipopt::Number;

  Tnlp(const Problem& p, Eigen::VectorXd q0, Eigen::VectorXd scale, Eigen::VectorXd lo, Eigen::VectorXd hi)
      : p_(p), q_(std::move(q0)), scale_(std::move(scale)), lo_(std::move(lo)), hi_(std::move(hi)) {}

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac_g, Index& nnz_h_lag, IndexStyleEnum& style) override {
    n = static_cast<Index>(p_.free().size());
    m = 0;
    nnz_jac_g = 0;
    nnz_h_lag = n * (n + 1) / 2;
    style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Index n, Number* x_l, Number* x_u, Index, Number*, Number*) override {
    for (Index i = 0; i < n; ++i) {
      const int k = p_.free()[static_cast<std::size_t>(i)];
      x_l[i] = lo_[k] / scale_[k];
      x_u[i] = hi_[k] / scale_[k];
      if (x_l[i] > x_u[i]) std::swap(x_l[i], x_u[i]);
    }
    return true;
  }
  bool get_starting_point(Index n, bool, Number* x, bool, Number*, Number*, Index, bool, Number*) override {
    for (Index i = 0; i < n; ++i) {
      const int k = p_.free()[static_cast<std::size_t>(i)];
      x[i] = q_[k] / scale_[k];
    }
    return true;
  }
  bool eval_f(Index n, const Number* x, bool new_x, Number& f) override {
    update(n, x, new_x);
    f = e_.f;
    return std::isfinite(f);
  }
  bool eval_grad_f(Index n, const Number* x, bool new_x, Number* g) override {
    update(n, x, new_x);
    for (Index i = 0; i < n; ++i) {
      const int k = p_.free()[static_cast<std::size_t>(i)];
      g[i] = e_.g[k] * scale_[k];
    }
    return true;
  }
  bool eval_g(Index, const Number*, bool, Index, Number*) override { return true; }
  bool eval_jac_g(Index, const Number*, bool, Index, Index, Index*, Index*, Number*) override { return true; }
  bool eval_h(Index n, const Number* x, bool new_x, Number obj_factor, Index, const Number*, bool, Index,
              Index* irow, Index* jcol, Number* values) override {
    Index idx = 0;
    if (values == nullptr) {
      for (Index i = 0; i < n; ++i) {
        for (Index j = 0; j <= i; ++j) {
          irow[idx] = i;
          jcol[idx] = j;
          ++idx;
        }
      }
      return true;
    }
    update(n, x, new_x);
    for (Index i = 0; i < n; ++i) {
      const int a = p_.free()[static_cast<std::size_t>(i)];
      for (Index j = 0; j <= i; ++j) {
        const int b = p_.free()[static_cast<std::size_t>(j)];
        values[idx++] = obj_factor * e_.h(a, b) * scale_[a] * scale_[b];
      }
    }
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number*, const Number*, Index,
                         const Number*, const Number*, Number, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    set(n, x);
  }
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number,
                             Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    return true;
  }

  const Eigen::VectorXd& q() const { return q_; }
  int iterations = 0;

 private:
  void set(Index n, const Number* x) {
    for (Index i = 0; i < n; ++i) {
      const int k = p_.free()[static_cast<std::size_t>(i)];
      q_[k] = x[i] * scale_[k];
    }
  }
  void update(Index n, const Number* x, bool new_x) {
    if (!new_x && have_) return;
    set(n, x);
    e_ = p_.evaluate(q_);
    have_ = true;
  }

  const Problem& p_;
  Eigen::VectorXd q_, scale_, lo_, hi_;
  Evaluation e_;
  bool have_ = false;
};

// The start point: an equation-error least-squares fit of ω(t+M) − ω(t) = ∫ (model right-hand side) dt over
// windows of M = 0.2 s, linear in (a, b, c, c·u_dz, d, c·β, a·θ_0) once the dead-zone's switching is taken as
// |u| > 0.25 V. Cheap, and close enough that the output-error fit starts in the right basin (an output error
// over tens of seconds of a lightly damped swing has local minima a frequency error of a few % away).
Eigen::VectorXd equation_error_start(const std::vector<Prepared>& data, const Extras& ex, int full) {
  std::vector<std::array<double, 8>> rows;  // regressors 0..6, target 7
  for (const auto& d : data) {
    const auto win = static_cast<std::size_t>(std::max(1.0, std::round(0.2 / d.h)));
    for (std::size_t k0 = 0; k0 + win < d.th.size(); k0 += win) {
      bool usable = true;
      std::array<double, 8> r{};
      for (std::size_t k = k0; k < k0 + win; ++k) {
        if (d.validation[k]) usable = false;
        const double th = 0.5 * (d.th_smooth[k] + d.th_smooth[k + 1]);
        const double om = 0.5 * (d.om[k] + d.om[k + 1]);
        const double u = d.u[k];
        const double on = std::abs(u) > 0.25 ? (u > 0 ? 1.0 : -1.0) : 0.0;
        r[0] += -std::sin(th) * d.h;
        r[1] += -om * d.h;
        r[2] += u * d.h;
        r[3] += -on * d.h;                                // c·u_dz
        r[4] += d.h;                                      // d
        r[5] += on * u * u / kThrustCurvatureRefV * d.h;  // c·β (v ≈ |u|)
        r[6] += -std::cos(th) * d.h;  // a·θ_0 (sin(θ_m + θ_0) ≈ sin θ_m + θ_0 cos θ_m)
      }
      r[7] = d.om[k0 + win] - d.om[k0];
      if (usable) rows.push_back(r);
    }
  }
  std::vector<int> cols = {0, 1, 2};
  if (ex.dead_zone) cols.push_back(3);
  if (ex.imbalance) cols.push_back(4);
  if (ex.thrust_curvature) cols.push_back(5);
  if (ex.encoder_offset) cols.push_back(6);
  Eigen::MatrixXd a(static_cast<Eigen::Index>(rows.size()), static_cast<Eigen::Index>(cols.size()));
  Eigen::VectorXd b(static_cast<Eigen::Index>(rows.size()));
  for (std::size_t i = 0; i < rows.size(); ++i) {
    for (std::size_t j = 0; j < cols.size(); ++j) {
      a(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(j)) =
          rows[i][static_cast<std::size_t>(cols[j])];
    }
    b[static_cast<Eigen::Index>(i)] = rows[i][7];
  }
  Eigen::VectorXd sol = a.colPivHouseholderQr().solve(b);
  std::array<double, 7> c{};
  for (std::size_t j = 0; j < cols.size(); ++j)
    c[static_cast<std::size_t>(cols[j])] = sol[static_cast<Eigen::Index>(j)];
  Eigen::VectorXd q = Eigen::VectorXd::Zero(full);
  // Keep the start inside the bounds; a failed regression (no excitation) falls back on the paper's values.
  const auto safe = [](double v, double lo, double hi, double fallback) {
    return std::isfinite(v) && v > lo && v < hi ? v : fallback;
  };
  q[kGravityCoef] = safe(c[0], 0.05, 20.0, 0.8185);
  q[kDampingCoef] = safe(c[1], 0.001, 5.0, 0.0503);
  q[kInputGain] = safe(c[2], 1e-3, 5.0, 0.0682);
  q[kDeadZone] = ex.dead_zone ? std::clamp(c[3] / q[kInputGain], 0.0, 1.4) : 0.0;
  q[kImbalance] = ex.imbalance ? std::clamp(c[4], -1.5, 1.5) : 0.0;
  q[kCurvature] = ex.thrust_curvature ? std::clamp(c[5] / q[kInputGain], -0.5, 2.0) : 0.0;
  q[kEncoderOffset] = ex.encoder_offset ? std::clamp(c[6] / q[kGravityCoef], -0.3, 0.3) : 0.0;
  for (std::size_t s = 0; s < data.size(); ++s) {
    q[kShared + 2 * static_cast<int>(s)] = data[s].th_smooth[0] + q[kEncoderOffset];
    q[kShared + 2 * static_cast<int>(s) + 1] = data[s].om[0];
  }
  return q;
}

}  // namespace

// Integrated autocorrelation time of a residual (1 for white noise): how many samples carry one sample's
// worth of independent information. Summed until the autocorrelation first drops below 0.05.
double correlation_time(const std::vector<double>& r) {
  const std::size_t n = r.size();
  if (n < 10) return 1.0;
  double mean = 0.0;
  for (double v : r) mean += v;
  mean /= static_cast<double>(n);
  double c0 = 0.0;
  for (double v : r) c0 += (v - mean) * (v - mean);
  if (!(c0 > 0.0)) return 1.0;
  double tau = 1.0;
  const std::size_t max_lag = std::min<std::size_t>(n / 4, 5000);
  for (std::size_t lag = 1; lag < max_lag; ++lag) {
    double c = 0.0;
    for (std::size_t k = lag; k < n; ++k) c += (r[k] - mean) * (r[k - lag] - mean);
    const double rho = c / c0;
    if (rho < 0.05) break;
    tau += 2.0 * rho;
  }
  return tau;
}

const char* param_name(int p) {
  static const char* names[] = {"gravity",     "damping",          "input_gain",    "imbalance",
                                "dead_zone_v", "thrust_curvature", "encoder_offset"};
  return p >= 0 && p < kParamCount ? names[p] : "?";
}

const char* param_unit(int p) {
  static const char* units[] = {"1/s²", "1/s", "rad/(s²·V)", "rad/s²", "V", "1", "rad"};
  return p >= 0 && p < kParamCount ? units[p] : "";
}

std::vector<double> rate_estimate(const std::vector<double>& pitch, double period_s, double half_width_s) {
  std::vector<double> slope, value;
  local_line(pitch, period_s, std::max(1, static_cast<int>(std::lround(half_width_s / period_s))), slope,
             value);
  return slope;
}

sim::PitchModel identified_model(const FitResult& r) {
  return {r.params[kGravityCoef].value, r.params[kDampingCoef].value, r.params[kInputGain].value};
}

FitResult fit(const std::vector<Series>& series, const FitOptions& o) {
  const auto wall0 = std::chrono::steady_clock::now();
  if (series.empty()) throw std::invalid_argument("fit: no data");
  std::vector<Prepared> data;
  for (const auto& s : series) {
    Prepared d;
    d.h = s.period_s;
    d.th = s.pitch_rad;
    d.u = s.voltage;
    const int half = std::max(1, static_cast<int>(std::lround(o.derivative_half_width_s / d.h)));
    local_line(d.th, d.h, half, d.om, d.th_smooth);
    d.validation.assign(d.th.size(), false);
    if (o.validation_every > 0) {
      const auto block = static_cast<std::size_t>(std::max(1.0, std::round(o.block_s / d.h)));
      for (std::size_t k = 0; k < d.th.size(); ++k) {
        d.validation[k] = (k / block) % static_cast<std::size_t>(o.validation_every) ==
                          static_cast<std::size_t>(o.validation_every - 1);
      }
    }
    data.push_back(std::move(d));
  }
  const Problem problem(data, o);
  const int full = problem.full_size();
  Eigen::VectorXd q0 = equation_error_start(data, o.extras, full);

  Eigen::VectorXd scale(full), lo(full), hi(full);
  for (int p = 0; p < kParamCount; ++p) {
    lo[p] = kLower[static_cast<std::size_t>(p)];
    hi[p] = kUpper[static_cast<std::size_t>(p)];
  }
  scale[kGravityCoef] = q0[kGravityCoef];
  scale[kDampingCoef] = std::max(q0[kDampingCoef], 0.01);
  scale[kInputGain] = q0[kInputGain];
  scale[kImbalance] = 0.1;
  scale[kDeadZone] = 1.0;
  scale[kCurvature] = 0.1;
  scale[kEncoderOffset] = 0.01;
  for (std::size_t s = 0; s < data.size(); ++s) {
    const int i0 = kShared + 2 * static_cast<int>(s);
    scale[i0] = 0.1;
    scale[i0 + 1] = 0.1;
    lo[i0] = -std::numbers::pi;
    hi[i0] = std::numbers::pi;
    lo[i0 + 1] = -20.0;
    hi[i0 + 1] = 20.0;
  }

  FitResult res;
  res.criterion_start = problem.evaluate(q0).f;

  ctl::register_dense_kkt_solver();
  Ipopt::SmartPtr<Tnlp> tnlp = new Tnlp(problem, q0, scale, lo, hi);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = new Ipopt::IpoptApplication(false);
  auto opts = app->Options();
  opts->SetIntegerValue("print_level", 0);
  opts->SetStringValue("sb", "yes");
  // A dense 9-variable problem: the dense LDLᵀ behind MA27's interface (controllers/dense_kkt_solver.hpp)
  // rather than MUMPS and its process-wide state.
  opts->SetStringValue("linear_solver", "ma27");
  opts->SetStringValue("linear_system_scaling", "none");
  opts->SetNumericValue("tol", 1e-9);
  opts->SetNumericValue("acceptable_tol", 1e-6);
  opts->SetIntegerValue("max_iter", o.max_iterations);
  opts->SetStringValue("mu_strategy", "adaptive");
  if (app->Initialize(std::string()) != Ipopt::Solve_Succeeded) {
    throw std::runtime_error("fit: Ipopt's initialisation failed");
  }
  Ipopt::SmartPtr<Ipopt::TNLP> base = GetRawPtr(tnlp);
  const Ipopt::ApplicationReturnStatus status = app->OptimizeTNLP(base);
  switch (status) {
    case Ipopt::Solve_Succeeded:
      res.solver_status = "solved";
      break;
    case Ipopt::Solved_To_Acceptable_Level:
      res.solver_status = "solved to acceptable level";
      break;
    case Ipopt::Maximum_Iterations_Exceeded:
      res.solver_status = "iteration limit";
      break;
    case Ipopt::Search_Direction_Becomes_Too_Small:
      res.solver_status = "step too small";
      break;
    default:
      res.solver_status = "failed (Ipopt status " + std::to_string(static_cast<int>(status)) + ")";
  }
  res.converged = status == Ipopt::Solve_Succeeded || status == Ipopt::Solved_To_Acceptable_Level ||
                  status == Ipopt::Search_Direction_Becomes_Too_Small;
  res.iterations = tnlp->iterations;
  // A failed solve keeps the better of its last point and the start.
  Eigen::VectorXd q = tnlp->q();
  std::vector<Trace> traces(data.size());
  Evaluation e = problem.evaluate(q, &traces);
  if (!(e.f <= res.criterion_start)) {
    q = q0;
    traces.assign(data.size(), Trace{});
    e = problem.evaluate(q, &traces);
  }
  res.criterion = e.f;

  // Residuals of θ over the fit samples: noise, correlation time, and the Fisher information of θ (the
  // rate estimate is a function of the same θ samples and adds no information of its own).
  std::vector<double> r_fit;
  std::vector<double> d_fit;
  double ss_th = 0, ss_om = 0, sv_th = 0, sv_om = 0;
  std::size_t n_fit = 0, n_val = 0;
  double fit_min = kInf, fit_max = -kInf, fit_omin = kInf, fit_omax = -kInf;
  for (std::size_t s = 0; s < data.size(); ++s) {
    const auto& d = data[s];
    auto& tr = traces[s];
    for (std::size_t k = 0; k < d.th.size(); ++k) {
      tr.t_s.push_back(static_cast<double>(k) * d.h);
      tr.pitch_meas.push_back(d.th[k]);
      tr.rate_meas.push_back(d.om[k]);
      tr.voltage.push_back(d.u[k]);
      tr.validation.push_back(d.validation[k]);
      if (d.validation[k]) continue;
      const double r = d.th[k] - tr.pitch_sim[k];
      if (!r_fit.empty() && k > 0 && !d.validation[k - 1]) d_fit.push_back(r - r_fit.back());
      r_fit.push_back(r);
      ss_th += r * r;
      ss_om += (d.om[k] - tr.rate_sim[k]) * (d.om[k] - tr.rate_sim[k]);
      ++n_fit;
      fit_min = std::min(fit_min, d.th[k]);
      fit_max = std::max(fit_max, d.th[k]);
      fit_omin = std::min(fit_omin, d.om[k]);
      fit_omax = std::max(fit_omax, d.om[k]);
    }
  }
  res.fit_samples = n_fit;
  res.fit_part.rmse_pitch_rad = std::sqrt(ss_th / std::max<std::size_t>(1, n_fit));
  res.fit_part.rmse_rate_rad_s = std::sqrt(ss_om / std::max<std::size_t>(1, n_fit));
  res.fit_part.nrmse_pitch = res.fit_part.rmse_pitch_rad / std::max(1e-9, fit_max - fit_min);
  res.fit_part.nrmse_rate = res.fit_part.rmse_rate_rad_s / std::max(1e-9, fit_omax - fit_omin);
  {
    double v = 0.0;
    for (double x : d_fit) v += x * x;
    res.noise_std_rad = d_fit.empty() ? 0.0 : std::sqrt(v / static_cast<double>(d_fit.size()) / 2.0);
  }

  // Validation: each held-out block simulated from the measured state at its start, with the fitted
  // parameters (θ from the local line, ω from the rate estimate).
  double val_min = kInf, val_max = -kInf, val_omin = kInf, val_omax = -kInf;
  Model m;
  for (int p = 0; p < kParamCount; ++p) m.p[static_cast<std::size_t>(p)] = q[p];
  for (const auto& d : data) {
    std::size_t k = 0;
    while (k < d.th.size()) {
      if (!d.validation[k]) {
        ++k;
        continue;
      }
      SimState x = start_state(d.th_smooth[k] + q[kEncoderOffset], d.om[k]);
      for (; k < d.th.size() && d.validation[k]; ++k) {
        const double rt = d.th[k] - (x.th - q[kEncoderOffset]);
        const double ro = d.om[k] - x.om;
        sv_th += rt * rt;
        sv_om += ro * ro;
        ++n_val;
        val_min = std::min(val_min, d.th[k]);
        val_max = std::max(val_max, d.th[k]);
        val_omin = std::min(val_omin, d.om[k]);
        val_omax = std::max(val_omax, d.om[k]);
        if (k + 1 < d.th.size()) rk4(m, x, d.u[k], d.h);
      }
    }
  }
  res.validation_samples = n_val;
  if (n_val > 0) {
    res.validation.rmse_pitch_rad = std::sqrt(sv_th / static_cast<double>(n_val));
    res.validation.rmse_rate_rad_s = std::sqrt(sv_om / static_cast<double>(n_val));
    res.validation.nrmse_pitch = res.validation.rmse_pitch_rad / std::max(1e-9, val_max - val_min);
    res.validation.nrmse_rate = res.validation.rmse_rate_rad_s / std::max(1e-9, val_omax - val_omin);
  }

  // Uncertainty: the Fisher information of θ under its residual variance, each residual worth 1/τ of an
  // independent sample (τ the integrated autocorrelation time, which grows with model error), inverted on
  // the free parameters; directions the data do not constrain (eigenvalues below 1e-10 of the largest, in
  // scaled units) give an infinite σ to every parameter that loads on them.
  const auto& fr = problem.free();
  const auto nfree = static_cast<Eigen::Index>(fr.size());
  Eigen::MatrixXd fisher = Eigen::MatrixXd::Zero(nfree, nfree);
  {
    Model mm = m;
    std::vector<double> jr(fr.size());
    for (std::size_t s = 0; s < data.size(); ++s) {
      const auto& d = data[s];
      const int i0 = kShared + 2 * static_cast<int>(s);
      SimState x = start_state(q[i0], q[i0 + 1]);
      Eigen::VectorXd row(nfree);
      for (std::size_t k = 0; k < d.th.size(); ++k) {
        if (!d.validation[k]) {
          for (Eigen::Index i = 0; i < nfree; ++i) {
            const int p = fr[static_cast<std::size_t>(i)];
            double v;
            if (p < kShared) {
              v = x.s_th[static_cast<std::size_t>(p)] - (p == kEncoderOffset ? 1.0 : 0.0);
            } else if (p == i0) {
              v = x.s_th[kShared];
            } else if (p == i0 + 1) {
              v = x.s_th[kShared + 1];
            } else {
              v = 0.0;
            }
            row[i] = v * scale[p];
          }
          fisher.selfadjointView<Eigen::Lower>().rankUpdate(row, 1.0);
        }
        if (k + 1 < d.th.size()) rk4(mm, x, d.u[k], d.h);
      }
    }
    const Eigen::MatrixXd full_f = fisher.selfadjointView<Eigen::Lower>();
    fisher = full_f;
  }
  const double sigma2 =
      ss_th / std::max<double>(1.0, static_cast<double>(n_fit) - static_cast<double>(nfree));
  const double tau = correlation_time(r_fit);
  fisher /= std::max(1e-30, sigma2 * tau);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(fisher);
  const Eigen::VectorXd lam = eig.eigenvalues();
  const Eigen::MatrixXd vec = eig.eigenvectors();
  const double lam_max = lam.maxCoeff();
  Eigen::VectorXd var = Eigen::VectorXd::Zero(nfree);
  std::vector<bool> unbounded(fr.size(), false);
  for (Eigen::Index j = 0; j < nfree; ++j) {
    if (lam[j] <= 1e-10 * lam_max) {
      for (Eigen::Index i = 0; i < nfree; ++i) {
        if (std::abs(vec(i, j)) > 0.05) unbounded[static_cast<std::size_t>(i)] = true;
      }
      continue;
    }
    for (Eigen::Index i = 0; i < nfree; ++i) var[i] += vec(i, j) * vec(i, j) / lam[j];
  }
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(nfree, nfree);
  for (Eigen::Index j = 0; j < nfree; ++j) {
    if (lam[j] > 1e-10 * lam_max) cov += vec.col(j) * vec.col(j).transpose() / lam[j];
  }
  auto sigma_of = [&](int p) {
    for (Eigen::Index i = 0; i < nfree; ++i) {
      if (fr[static_cast<std::size_t>(i)] == p) {
        return unbounded[static_cast<std::size_t>(i)] ? kInf : std::sqrt(var[i]) * scale[p];
      }
    }
    return 0.0;
  };
  auto cov_of = [&](int a, int b) {
    Eigen::Index ia = -1, ib = -1;
    for (Eigen::Index i = 0; i < nfree; ++i) {
      if (fr[static_cast<std::size_t>(i)] == a) ia = i;
      if (fr[static_cast<std::size_t>(i)] == b) ib = i;
    }
    return ia < 0 || ib < 0 ? 0.0 : cov(ia, ib) * scale[a] * scale[b];
  };
  for (int p = 0; p < kParamCount; ++p) {
    auto& pe = res.params[static_cast<std::size_t>(p)];
    pe.fitted = switched_on(o.extras, p);
    pe.value = q[p];
    if (!pe.fitted) continue;
    pe.std_error = sigma_of(p);
    const double resol = kRelative[static_cast<std::size_t>(p)]
                             ? kResolution[static_cast<std::size_t>(p)] * std::abs(pe.value)
                             : kResolution[static_cast<std::size_t>(p)];
    pe.determined = std::isfinite(pe.std_error) && pe.std_error <= resol;
    const double span = hi[p] - lo[p];
    pe.at_bound = std::abs(pe.value - lo[p]) < 1e-6 * span || std::abs(pe.value - hi[p]) < 1e-6 * span;
  }
  for (std::size_t s = 0; s < data.size(); ++s) {
    res.initial_state.push_back(
        {q[kShared + 2 * static_cast<int>(s)], q[kShared + 2 * static_cast<int>(s) + 1]});
  }
  const double a = q[kGravityCoef], b = q[kDampingCoef], c = q[kInputGain];
  const double sa = res.params[kGravityCoef].std_error, sb = res.params[kDampingCoef].std_error;
  res.j_p = kCmDistanceM * kBodyMassKg * kGravity / a;
  res.j_p_std = res.j_p * sa / a;
  res.k_d = b * res.j_p;
  const double rel2 = (b > 0.0 ? sb * sb / (b * b) : kInf) + sa * sa / (a * a) -
                      (b > 0.0 ? 2.0 * cov_of(kGravityCoef, kDampingCoef) / (a * b) : 0.0);
  res.k_d_std = std::isfinite(rel2) ? res.k_d * std::sqrt(std::max(0.0, rel2)) : kInf;
  res.k_u = c / 2.0;
  res.k_u_std = res.params[kInputGain].std_error / 2.0;
  res.traces = std::move(traces);
  res.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  return res;
}

}  // namespace aero2::ident
