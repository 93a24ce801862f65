#include "aero2/controllers/linear_design.hpp"

#include <cmath>
#include <string>
#include <unsupported/Eigen/MatrixFunctions>

// SLICOT (Fortran 77): SB02MD solves continuous- and discrete-time algebraic Riccati equations by the Schur
// vector method. gfortran passes the length of each CHARACTER argument as a trailing size_t.
extern "C" void sb02md_(  // NOLINT(readability-identifier-naming): SLICOT's Fortran symbol
    const char* dico, const char* hinv, const char* uplo, const char* scal, const char* sort, const int* n,
    double* a, const int* lda, double* g, const int* ldg, double* q, const int* ldq, double* rcond,
    double* wr, double* wi, double* s, const int* lds, double* u, const int* ldu, int* iwork, double* dwork,
    const int* ldwork, int* bwork, int* info, std::size_t, std::size_t, std::size_t, std::size_t,
    std::size_t);

namespace aero2::ctl {

StateSpace linearised_pitch_model(const sim::PitchModel& model) {
  StateSpace s;
  s.a.resize(2, 2);
  s.a << 0.0, 1.0, -model.gravity, -model.damping;
  s.b.resize(2, 1);
  s.b << 0.0, model.input_gain;
  s.c.resize(1, 2);
  s.c << 1.0, 0.0;
  return s;
}

StateSpace discretise_zoh(const StateSpace& continuous, double period_s) {
  const Eigen::Index n = continuous.a.rows();
  const Eigen::Index m = continuous.b.cols();
  Eigen::MatrixXd block = Eigen::MatrixXd::Zero(n + m, n + m);
  block.topLeftCorner(n, n) = continuous.a * period_s;
  block.topRightCorner(n, m) = continuous.b * period_s;
  const Eigen::MatrixXd e = block.exp();
  return StateSpace{e.topLeftCorner(n, n), e.topRightCorner(n, m), continuous.c};
}

namespace {

Eigen::MatrixXd solve_riccati(char dico, const Eigen::MatrixXd& a, const Eigen::MatrixXd& b,
                              const Eigen::MatrixXd& q, const Eigen::MatrixXd& r) {
  const int n = static_cast<int>(a.rows());
  if (a.cols() != n || b.rows() != n || q.rows() != n || q.cols() != n || r.rows() != b.cols() ||
      r.cols() != b.cols()) {
    throw DesignError("Riccati equation: matrix dimensions do not agree");
  }
  if (!is_positive_definite(r)) throw DesignError("Riccati equation: R must be positive definite");
  if (!is_positive_semidefinite(q)) throw DesignError("Riccati equation: Q must be positive semidefinite");
  Eigen::MatrixXd a_work = a;
  Eigen::MatrixXd g = b * r.ldlt().solve(b.transpose());
  Eigen::MatrixXd x = 0.5 * (q + q.transpose());
  const int n2 = 2 * n;
  std::vector<double> wr(n2), wi(n2), s(static_cast<std::size_t>(n2 * n2)),
      u(static_cast<std::size_t>(n2 * n2));
  std::vector<int> iwork(n2), bwork(n2);
  const int ldwork = std::max(3, 6 * n) * 4;
  std::vector<double> dwork(ldwork);
  double rcond = 0.0;
  int info = 0;
  // For the discrete equation, SB02MD's 'I' builds the symplectic matrix whose stable eigenvalues give the
  // stabilising solution ('D' yields the anti-stabilising one); it is ignored for the continuous equation.
  const char hinv = 'I';
  const char uplo = 'U';
  const char scal = 'G';
  const char sort = 'S';
  sb02md_(&dico, &hinv, &uplo, &scal, &sort, &n, a_work.data(), &n, g.data(), &n, x.data(), &n, &rcond,
          wr.data(), wi.data(), s.data(), &n2, u.data(), &n2, iwork.data(), dwork.data(), &ldwork,
          bwork.data(), &info, 1, 1, 1, 1, 1);
  if (info != 0) {
    throw DesignError(std::string("Riccati equation has no stabilising solution (SLICOT SB02MD info=") +
                      std::to_string(info) + "): check that the model is stabilisable and the weights");
  }
  // SB02MD returns the upper triangle; symmetrise.
  Eigen::MatrixXd sym = x.triangularView<Eigen::Upper>();
  sym.triangularView<Eigen::StrictlyLower>() = sym.transpose().triangularView<Eigen::StrictlyLower>();
  if (!sym.allFinite()) throw DesignError("Riccati equation: solver returned non-finite values");
  return sym;
}

}  // namespace

Eigen::MatrixXd solve_care(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                           const Eigen::MatrixXd& r) {
  return solve_riccati('C', a, b, q, r);
}

Eigen::MatrixXd solve_dare(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                           const Eigen::MatrixXd& r) {
  return solve_riccati('D', a, b, q, r);
}

Eigen::MatrixXd lqr_gain(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                         const Eigen::MatrixXd& r, Eigen::MatrixXd* riccati) {
  const Eigen::MatrixXd x = solve_care(a, b, q, r);
  if (riccati != nullptr) *riccati = x;
  Eigen::MatrixXd k = r.ldlt().solve(b.transpose() * x);
  // Defensive: the gain must stabilise the model, whatever the solver returned.
  if ((a - b * k).eigenvalues().real().maxCoeff() >= 0.0)
    throw DesignError("LQR gain does not stabilise the model");
  return k;
}

Eigen::MatrixXd dlqr_gain(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b, const Eigen::MatrixXd& q,
                          const Eigen::MatrixXd& r, Eigen::MatrixXd* riccati) {
  const Eigen::MatrixXd x = solve_dare(a, b, q, r);
  if (riccati != nullptr) *riccati = x;
  const Eigen::MatrixXd lhs = r + b.transpose() * x * b;
  Eigen::MatrixXd k = lhs.ldlt().solve(b.transpose() * x * a);
  if ((a - b * k).eigenvalues().cwiseAbs().maxCoeff() >= 1.0) {
    throw DesignError("discrete LQR gain does not stabilise the model");
  }
  return k;
}

Eigen::VectorXd place_observer(const Eigen::MatrixXd& a, const Eigen::RowVectorXd& c,
                               const std::vector<double>& poles) {
  const Eigen::Index n = a.rows();
  if (static_cast<Eigen::Index>(poles.size()) != n) {
    throw DesignError("observer: need " + std::to_string(n) + " poles, got " + std::to_string(poles.size()));
  }
  Eigen::MatrixXd obs(n, n);
  Eigen::RowVectorXd row = c;
  for (Eigen::Index i = 0; i < n; ++i) {
    obs.row(i) = row;
    row = row * a;
  }
  Eigen::FullPivLU<Eigen::MatrixXd> lu(obs);
  if (lu.rank() < n) throw DesignError("observer: the model is not observable from the pitch");
  // φ(A) = Π (A − p_i I), L = φ(A)·O⁻¹·e_n.
  Eigen::MatrixXd phi = Eigen::MatrixXd::Identity(n, n);
  for (double p : poles) phi = phi * (a - p * Eigen::MatrixXd::Identity(n, n));
  Eigen::VectorXd en = Eigen::VectorXd::Zero(n);
  en(n - 1) = 1.0;
  return phi * lu.solve(en);
}

bool is_positive_definite(const Eigen::MatrixXd& m) {
  if (m.rows() != m.cols() || !m.allFinite()) return false;
  if ((m - m.transpose()).cwiseAbs().maxCoeff() > 1e-9 * (1.0 + m.cwiseAbs().maxCoeff())) return false;
  Eigen::LLT<Eigen::MatrixXd> llt(m);
  return llt.info() == Eigen::Success;
}

bool is_positive_semidefinite(const Eigen::MatrixXd& m) {
  if (m.rows() != m.cols() || !m.allFinite()) return false;
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(0.5 * (m + m.transpose()));
  return es.eigenvalues().minCoeff() >= -1e-12 * (1.0 + m.cwiseAbs().maxCoeff());
}

Eigen::Vector3d pitch_observer_gain(const sim::PitchModel& model, double period_s,
                                    const std::vector<double>& continuous_poles) {
  const StateSpace plant = linearised_pitch_model(model);
  StateSpace obs;
  obs.a = Eigen::MatrixXd::Zero(3, 3);
  obs.a.topLeftCorner(2, 2) = plant.a;
  obs.a(1, 2) = 1.0;
  obs.b = Eigen::MatrixXd::Zero(3, 1);
  obs.b(1, 0) = model.input_gain;
  obs.c = Eigen::MatrixXd::Zero(1, 3);
  obs.c(0, 0) = 1.0;
  const StateSpace obs_d = discretise_zoh(obs, period_s);
  std::vector<double> z_poles;
  for (double p : continuous_poles) z_poles.push_back(std::exp(p * period_s));
  const Eigen::VectorXd l_pred = place_observer(obs_d.a, obs_d.c.row(0), z_poles);
  // Current-estimator gain: same error eigenvalues, correction with the newest measurement.
  return obs_d.a.partialPivLu().solve(l_pred);
}

}  // namespace aero2::ctl
