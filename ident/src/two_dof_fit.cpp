// The 2-DOF experiment and its equation-error fit (two_dof_fit.hpp, docs/two-dof.md "Identification").
#include "aero2/ident/two_dof_fit.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>
#include <stdexcept>

#include "aero2/ident/fit.hpp"

namespace aero2::ident {

namespace {

ctl::ExcitationSpec prbs(double amplitude_v, int order, double bit_s, double duration_s, double settle_s) {
  ctl::ExcitationSpec s;
  s.name = "two_dof_prbs";
  s.kind = ctl::ExcitationKind::prbs;
  s.closed_loop = true;
  s.amplitude_v = amplitude_v;
  s.order = order;
  s.bit_s = bit_s;
  s.duration_s = duration_s;
  s.settle_s = settle_s;
  return s;
}

// The thrust map of two_dof_plant.hpp with a known dead-zone (the delivered-voltage scale is one factor of
// every input gain and cannot be told apart from them).
double thrust(double v, double dead_zone, double limit) {
  const double s = std::clamp(v, -limit, limit);
  if (std::abs(s) <= dead_zone) return 0.0;
  return s > 0.0 ? s - dead_zone : s + dead_zone;
}

// One first-order stage λ/(s + λ) by the Tustin rule; three in series are F(s). With Tustin, s·L = λ(1 − L)
// holds exactly, so the filtered derivatives follow from the stages without differencing:
//   F·s·x = λ(x₂ − x₃),  F·s²·x = λ²(x₁ − 2x₂ + x₃),   x_i = Lⁱ·x.
struct Cascade {
  std::vector<double> x1, x2, x3;
};

std::vector<double> stage(const std::vector<double>& in, double lambda, double h) {
  const double a = 0.5 * lambda * h;
  const double c1 = (1.0 - a) / (1.0 + a);
  const double c0 = a / (1.0 + a);
  std::vector<double> out(in.size());
  double y = 0.0, prev = 0.0;  // the record starts at rest: zero state
  for (std::size_t k = 0; k < in.size(); ++k) {
    y = c1 * y + c0 * (in[k] + prev);
    prev = in[k];
    out[k] = y;
  }
  return out;
}

Cascade cascade(const std::vector<double>& in, double lambda, double h) {
  Cascade c;
  c.x1 = stage(in, lambda, h);
  c.x2 = stage(c.x1, lambda, h);
  c.x3 = stage(c.x2, lambda, h);
  return c;
}

struct RowFit {
  Eigen::VectorXd coef, std_error, vif;
  double residual_rms = 0.0;
};

// Least squares y ≈ Φ·c on column-scaled Φ (QR); covariance σ²·τ·(ΦᵀΦ)⁻¹ with τ the residual's correlation
// time (the filtered residual is far from white).
RowFit solve(const Eigen::MatrixXd& phi, const Eigen::VectorXd& y) {
  const Eigen::VectorXd scale = phi.colwise().norm().transpose().cwiseMax(1e-300);
  const Eigen::MatrixXd ps = phi * scale.cwiseInverse().asDiagonal();
  const Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(ps);
  RowFit f;
  f.coef = qr.solve(y).cwiseQuotient(scale);
  const Eigen::VectorXd r = y - phi * f.coef;
  const auto n = static_cast<double>(y.size());
  f.residual_rms = std::sqrt(r.squaredNorm() / n);
  const double sigma2 = r.squaredNorm() / std::max(1.0, n - static_cast<double>(phi.cols()));
  const std::vector<double> rv(r.data(), r.data() + r.size());
  const double tau = correlation_time(rv);
  const Eigen::MatrixXd info = ps.transpose() * ps;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(info);
  // A (near-)singular information matrix: the std errors are infinite along its null directions.
  const Eigen::VectorXd lam = eig.eigenvalues();
  Eigen::VectorXd inv = Eigen::VectorXd::Zero(lam.size());
  for (Eigen::Index i = 0; i < lam.size(); ++i)
    inv(i) = lam(i) > 1e-14 * lam.maxCoeff() ? 1.0 / lam(i) : std::numeric_limits<double>::infinity();
  const Eigen::MatrixXd& v = eig.eigenvectors();
  f.std_error.resize(phi.cols());
  f.vif.resize(phi.cols());
  for (Eigen::Index j = 0; j < phi.cols(); ++j) {
    double var = 0.0;
    for (Eigen::Index i = 0; i < lam.size(); ++i)
      if (v(j, i) != 0.0) var += v(j, i) * v(j, i) * inv(i);
    f.std_error(j) = std::sqrt(sigma2 * tau * var) / scale(j);
    f.vif(j) = var;  // unit-norm columns: diag((ΦᵀΦ)⁻¹) is the variance inflation factor
  }
  return f;
}

TwoDofEstimate estimate(const RowFit& f, int j, double max_rel) {
  TwoDofEstimate e;
  e.value = f.coef(j);
  e.std_error = f.std_error(j);
  e.vif = f.vif(j);
  e.determined = std::isfinite(e.std_error) && e.std_error <= max_rel * std::abs(e.value);
  return e;
}

}  // namespace

TwoDofExperiment default_two_dof_experiment() {
  TwoDofExperiment e;
  e.pitch_rotor = prbs(6.0, 11, 0.1, 150.0, e.settle_s);
  e.yaw_rotor = prbs(6.0, 10, 0.14, 150.0, e.settle_s);
  return e;
}

TwoDofRecord run_two_dof_experiment(sim::TwoDofPlant& plant, const TwoDofExperiment& e) {
  const double h = e.lqi.period_s;
  const ctl::ExcitationPlan plan_p(e.pitch_rotor, h);
  const ctl::ExcitationPlan plan_y(e.yaw_rotor, h);
  ctl::TwoDofLqi lqi(e.lqi);
  plant.reset(sim::TwoDofState{});
  TwoDofRecord rec;
  rec.period_s = h;
  rec.pitch_count_rad = plant.pitch_counts_to_rad(1);
  rec.yaw_count_rad = plant.yaw_counts_to_rad(1);
  const std::uint64_t n = std::max(plan_p.ticks(), plan_y.ticks());
  for (auto* v : {&rec.pitch_rad, &rec.yaw_rad, &rec.v_pitch_rotor, &rec.v_yaw_rotor})
    v->reserve(static_cast<std::size_t>(n));
  const double limit = e.lqi.voltage_limit;
  double applied_p = 0.0, applied_y = 0.0;
  for (std::uint64_t k = 0; k < n; ++k) {
    const sim::TwoDofCounts c = plant.encoder_counts();
    const ctl::TwoDofMeasurement m{plant.pitch_counts_to_rad(c.pitch), plant.yaw_counts_to_rad(c.yaw),
                                   applied_p, applied_y};
    if (k == 0) lqi.reset(m);
    const ctl::TwoDofVoltages u = lqi.update(m, ctl::TwoDofReference{});
    applied_p = std::clamp(u.pitch_rotor + plan_p.voltage(k), -limit, limit);
    applied_y = std::clamp(u.yaw_rotor + plan_y.voltage(k), -limit, limit);
    rec.pitch_rad.push_back(m.pitch_rad);
    rec.yaw_rad.push_back(m.yaw_rad);
    rec.v_pitch_rotor.push_back(applied_p);
    rec.v_yaw_rotor.push_back(applied_y);
    plant.advance(applied_p, applied_y, h);
  }
  return rec;
}

TwoDofFitResult fit_two_dof(const TwoDofRecord& rec, const TwoDofFitOptions& o) {
  const std::size_t n = rec.pitch_rad.size();
  if (rec.yaw_rad.size() != n || rec.v_pitch_rotor.size() != n || rec.v_yaw_rotor.size() != n)
    throw std::invalid_argument("2-DOF fit: the record's four series differ in length");
  const double h = rec.period_s;
  const auto skip = static_cast<std::size_t>(std::ceil(o.skip_s / h));
  if (!(h > 0.0) || n < skip + 1000)
    throw std::invalid_argument("2-DOF fit: the record is shorter than skip_s plus 1000 samples");

  // Quantisation: the counters truncate (floor), so a reading is on average half a count below the angle.
  // The rest of it is noise of one count's width, which F's λ³/(s + λ)³ roll-off and the many samples
  // average.
  std::vector<double> th(n), ps(n), sin_th(n), tp(n), ty(n), ctp(n), cty(n), one(n, 1.0);
  for (std::size_t k = 0; k < n; ++k) {
    th[k] = rec.pitch_rad[k] + 0.5 * rec.pitch_count_rad;
    ps[k] = rec.yaw_rad[k] + 0.5 * rec.yaw_count_rad;
    sin_th[k] = std::sin(th[k]);
  }
  // Dead-zone: the commanded voltages pass the plant's thrust map with the dead-zone known from the 1-DOF
  // identification. The voltage at t_k is the mean of the thrusts held before and after it (v[k−1] over
  // t_{k−1}..t_k, v[k] over t_k..t_{k+1}): the angles are samples at t_k, the voltages a zero-order hold.
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t km = k == 0 ? 0 : k - 1;
    tp[k] = 0.5 * (thrust(rec.v_pitch_rotor[km], o.dead_zone_v, o.voltage_limit) +
                   thrust(rec.v_pitch_rotor[k], o.dead_zone_v, o.voltage_limit));
    ty[k] = 0.5 * (thrust(rec.v_yaw_rotor[km], o.dead_zone_v, o.voltage_limit) +
                   thrust(rec.v_yaw_rotor[k], o.dead_zone_v, o.voltage_limit));
    ctp[k] = std::cos(th[k]) * tp[k];
    cty[k] = std::cos(th[k]) * ty[k];
  }
  const double lam = o.filter_bandwidth_rad_s;
  const Cascade cth = cascade(th, lam, h), cps = cascade(ps, lam, h);
  const std::vector<double> f_sin = cascade(sin_th, lam, h).x3, f_tp = cascade(tp, lam, h).x3,
                            f_ty = cascade(ty, lam, h).x3, f_ctp = cascade(ctp, lam, h).x3,
                            f_cty = cascade(cty, lam, h).x3, f_one = cascade(one, lam, h).x3;

  const auto m = static_cast<Eigen::Index>(n - skip);
  Eigen::MatrixXd phi_p(m, 5), phi_y(m, 4);
  Eigen::VectorXd y_p(m), y_y(m);
  for (Eigen::Index i = 0; i < m; ++i) {
    const std::size_t k = skip + static_cast<std::size_t>(i);
    y_p(i) = lam * lam * (cth.x1[k] - 2.0 * cth.x2[k] + cth.x3[k]);
    y_y(i) = lam * lam * (cps.x1[k] - 2.0 * cps.x2[k] + cps.x3[k]);
    // θ̈ = −damping·θ̇ − gravity·sin θ + b_pp·T_p + b_py·T_y + d_θ (columns in this order, signs folded in)
    phi_p.row(i) << -lam * (cth.x2[k] - cth.x3[k]), -f_sin[k], f_tp[k], f_ty[k], f_one[k];
    // ψ̈ = −yaw_damping·ψ̇ + b_yp·cos θ·T_p + b_yy·cos θ·T_y + d_ψ
    phi_y.row(i) << -lam * (cps.x2[k] - cps.x3[k]), f_ctp[k], f_cty[k], f_one[k];
  }
  const RowFit fp = solve(phi_p, y_p), fy = solve(phi_y, y_y);

  TwoDofFitResult r;
  r.samples = static_cast<std::size_t>(m);
  r.pitch_residual_rms = fp.residual_rms;
  r.yaw_residual_rms = fy.residual_rms;
  const double q = o.max_relative_std;
  r.pitch_damping = estimate(fp, 0, q);
  r.pitch_gravity = estimate(fp, 1, q);
  r.b_pp = estimate(fp, 2, q);
  r.b_py = estimate(fp, 3, q);
  r.pitch_offset = estimate(fp, 4, q);
  r.yaw_damping = estimate(fy, 0, q);
  r.b_yp = estimate(fy, 1, q);
  r.b_yy = estimate(fy, 2, q);
  r.yaw_offset = estimate(fy, 3, q);
  r.pitch_offset.determined = r.yaw_offset.determined = true;  // offsets may be 0: not judged relative
  const Eigen::VectorXd a = phi_p.col(2).array() - phi_p.col(2).mean();
  const Eigen::VectorXd b = phi_p.col(3).array() - phi_p.col(3).mean();
  r.input_correlation = a.dot(b) / std::max(1e-300, a.norm() * b.norm());

  r.model.pitch_gravity = r.pitch_gravity.value;
  r.model.pitch_damping = r.pitch_damping.value;
  r.model.b_pp = r.b_pp.value;
  r.model.b_py = r.b_py.value;
  r.model.b_yp = r.b_yp.value;
  r.model.b_yy = r.b_yy.value;
  r.model.yaw_damping = r.yaw_damping.value;

  std::ostringstream why;
  // Judged: the four input gains and the yaw damping. Pitch gravity and damping are reported, not judged: the
  // LQI holds the pitch within a few degrees, where gravity and damping are small torques beside the
  // feedback's; the 1-DOF identification (open-loop swings, docs/identification.md) is their source.
  const std::pair<const char*, const TwoDofEstimate*> judged[] = {{"b_pp", &r.b_pp},
                                                                  {"b_py", &r.b_py},
                                                                  {"b_yp", &r.b_yp},
                                                                  {"b_yy", &r.b_yy},
                                                                  {"yaw_damping", &r.yaw_damping}};
  for (const auto& [name, e] : judged) {
    if (e->determined) continue;
    why << (why.tellp() > 0 ? "; " : "") << name << " not determined (" << e->value << " ± " << e->std_error
        << ")";
  }
  if (why.tellp() > 0 && std::abs(r.input_correlation) > 0.9)
    why << "; the two motors' thrusts are correlated " << r.input_correlation
        << ": excite both motors independently";
  r.diagnosis = why.str();
  r.determined = r.diagnosis.empty();
  return r;
}

}  // namespace aero2::ident
