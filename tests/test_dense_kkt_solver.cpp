// The dense KKT solver behind Ipopt's MA27 interface
// (controllers/include/aero2/controllers/dense_kkt_solver.hpp): its answers, inertia and error codes checked
// against Eigen, and the MPC's plans on it against MUMPS's.
#include <Eigen/Dense>
#include <catch2/catch.hpp>
#include <numbers>
#include <vector>

#include "aero2/controllers/dense_kkt_solver.hpp"
#include "aero2/controllers/mpc_design.hpp"
#include "aero2/controllers/mpc_solver.hpp"

using namespace aero2;
namespace dk = aero2::ctl::dense_kkt;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A symmetric matrix as MA27 triplets (1-based), the way Ipopt hands them over: some entries in the upper
// triangle, the diagonal split into two duplicate entries that the solver must sum.
struct Triplets {
  int n = 0;
  std::vector<int> irn, icn;
  std::vector<double> a;
};

Triplets to_triplets(const Eigen::MatrixXd& m) {
  Triplets t;
  t.n = static_cast<int>(m.rows());
  for (int j = 0; j < t.n; ++j) {
    for (int i = j; i < t.n; ++i) {
      if (m(i, j) == 0.0) continue;
      const bool upper = (i + j) % 2 == 1;  // alternate the triangle
      if (i == j) {
        t.irn.insert(t.irn.end(), {i + 1, i + 1});
        t.icn.insert(t.icn.end(), {j + 1, j + 1});
        t.a.insert(t.a.end(), {0.25 * m(i, j), 0.75 * m(i, j)});
      } else {
        t.irn.push_back(upper ? j + 1 : i + 1);
        t.icn.push_back(upper ? i + 1 : j + 1);
        t.a.push_back(m(i, j));
      }
    }
  }
  return t;
}

struct Factored {
  int info[20] = {};
  std::vector<double> a;
  std::vector<int> iw;
  int maxfrt = 0;
  int nsteps = 0;
};

// ma27ad, then ma27bd with Ipopt's default workspace factors (5 × the recommended sizes).
Factored factor(const Triplets& t, double la_factor = 5.0) {
  Factored f;
  int icntl[30];
  double cntl[5];
  dk::ma27id(icntl, cntl);
  int n = t.n;
  int nz = static_cast<int>(t.a.size());
  std::vector<int> iw(static_cast<std::size_t>(2 * nz + 3 * n + 1)), ikeep(static_cast<std::size_t>(3 * n)),
      iw1(static_cast<std::size_t>(2 * n));
  int liw = static_cast<int>(iw.size());
  int iflag = 0;
  double ops = 0.0;
  dk::ma27ad(&n, &nz, t.irn.data(), t.icn.data(), iw.data(), &liw, ikeep.data(), iw1.data(), &f.nsteps,
             &iflag, icntl, cntl, f.info, &ops);
  REQUIRE(f.info[0] == 0);
  int la = static_cast<int>(la_factor * f.info[4]);
  liw = 5 * f.info[5];
  f.a.assign(static_cast<std::size_t>(la), 0.0);
  std::copy(t.a.begin(), t.a.end(), f.a.begin());
  f.iw.assign(static_cast<std::size_t>(liw), 0);
  dk::ma27bd(&n, &nz, t.irn.data(), t.icn.data(), f.a.data(), &la, f.iw.data(), &liw, ikeep.data(), &f.nsteps,
             &f.maxfrt, iw1.data(), icntl, cntl, f.info);
  return f;
}

Eigen::VectorXd solve(Factored& f, int n, const Eigen::VectorXd& b) {
  Eigen::VectorXd x = b;
  int icntl[30] = {};
  double cntl[5] = {};
  std::vector<double> w(static_cast<std::size_t>(f.maxfrt));
  std::vector<int> iw1(static_cast<std::size_t>(f.nsteps));
  int la = static_cast<int>(f.a.size());
  int liw = static_cast<int>(f.iw.size());
  dk::ma27cd(&n, f.a.data(), &la, f.iw.data(), &liw, w.data(), &f.maxfrt, x.data(), iw1.data(), &f.nsteps,
             icntl, cntl);
  return x;
}

}  // namespace

TEST_CASE("dense KKT solver: a positive definite system is solved and has no negative eigenvalue",
          "[mpc][kkt]") {
  const int n = 12;
  Eigen::MatrixXd r = Eigen::MatrixXd::Random(n, n);
  const Eigen::MatrixXd m = r * r.transpose() + n * Eigen::MatrixXd::Identity(n, n);
  Factored f = factor(to_triplets(m));
  CHECK(f.info[0] == 0);
  CHECK(f.info[14] == 0);
  const Eigen::VectorXd b = Eigen::VectorXd::LinSpaced(n, -1.0, 2.0);
  const Eigen::VectorXd x = solve(f, n, b);
  CHECK((m * x - b).norm() <= 1e-12 * b.norm() * m.norm());
  // The values Ipopt wrote stay where it wrote them (it may factorise them again after a "call again").
  const Triplets t = to_triplets(m);
  CHECK(std::equal(t.a.begin(), t.a.end(), f.a.begin()));
}

TEST_CASE("dense KKT solver: a KKT matrix's inertia is (n, m, 0) and its solve is exact", "[mpc][kkt]") {
  // [H  Aᵀ; A  −δI] with H positive definite (5 × 5) and A of full row rank (3 × 5): 5 positive and 3
  // negative eigenvalues, what Ipopt asks of a correct step's matrix.
  const int nx = 5;
  const int m = 3;
  Eigen::MatrixXd h = Eigen::MatrixXd::Random(nx, nx);
  h = h * h.transpose() + Eigen::MatrixXd::Identity(nx, nx);
  const Eigen::MatrixXd a = Eigen::MatrixXd::Random(m, nx);
  Eigen::MatrixXd k = Eigen::MatrixXd::Zero(nx + m, nx + m);
  k.topLeftCorner(nx, nx) = h;
  k.bottomLeftCorner(m, nx) = a;
  k.topRightCorner(nx, m) = a.transpose();
  k.bottomRightCorner(m, m) = -1e-8 * Eigen::MatrixXd::Identity(m, m);
  Factored f = factor(to_triplets(k));
  CHECK(f.info[0] == 0);
  CHECK(f.info[14] == m);
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(k);
  CHECK((eig.eigenvalues().array() < 0.0).count() == m);  // the reference inertia
  const Eigen::VectorXd b = Eigen::VectorXd::Ones(nx + m);
  const Eigen::VectorXd x = solve(f, nx + m, b);
  CHECK((k * x - b).norm() <= 1e-9 * b.norm());

  // A negative definite Hessian block: every eigenvalue negative, counted through 2 × 2 pivots too.
  Factored g = factor(to_triplets(-k.topLeftCorner(nx, nx)));
  CHECK(g.info[0] == 0);
  CHECK(g.info[14] == nx);
}

TEST_CASE("dense KKT solver: singular matrices, bad indices and short workspaces get MA27's codes",
          "[mpc][kkt]") {
  // Rank 2 of 3: MA27's IFLAG 3 (Ipopt: singular, it perturbs the system) with the rank in IERROR.
  Eigen::MatrixXd s(3, 3);
  s << 1, 2, 3, 2, 4, 6, 3, 6, 10;
  Factored f = factor(to_triplets(s));
  CHECK(f.info[0] == 3);
  CHECK(f.info[1] == 2);

  // A non-finite value: singular, never a NaN step.
  Triplets t = to_triplets(Eigen::MatrixXd::Identity(2, 2));
  t.a[0] = std::numeric_limits<double>::quiet_NaN();
  CHECK(factor(t).info[0] == 3);

  // An index outside the matrix: MA27's warning IFLAG 1 from the analysis (Ipopt treats it as fatal).
  Triplets bad = to_triplets(Eigen::MatrixXd::Identity(2, 2));
  bad.irn.push_back(3);
  bad.icn.push_back(1);
  bad.a.push_back(1.0);
  int icntl[30];
  double cntl[5];
  dk::ma27id(icntl, cntl);
  int n = 2;
  int nz = static_cast<int>(bad.a.size());
  std::vector<int> iw(32), ikeep(6), iw1(4);
  int liw = 32;
  int nsteps = 0;
  int iflag = 0;
  int info[20];
  double ops = 0.0;
  dk::ma27ad(&n, &nz, bad.irn.data(), bad.icn.data(), iw.data(), &liw, ikeep.data(), iw1.data(), &nsteps,
             &iflag, icntl, cntl, info, &ops);
  CHECK(info[0] == 1);

  // LA below what the analysis recommended: IFLAG −4 and the size needed, so that Ipopt grows it and retries.
  const Triplets ok = to_triplets(Eigen::MatrixXd::Identity(4, 4));
  Factored shortf = factor(ok, 0.5);
  CHECK(shortf.info[0] == -4);
  CHECK(shortf.info[1] > static_cast<int>(shortf.a.size()));
}

TEST_CASE("MPC plans on the dense KKT solver equal MUMPS's, with and without soft pitch constraints",
          "[mpc][kkt]") {
  for (const bool constrained : {false, true}) {
    for (const auto form : {ctl::MpcFormulation::condensed, ctl::MpcFormulation::sparse}) {
      ctl::MpcParams p;  // the paper's MPC
      p.formulation = form;
      p.deadline_fraction = 1e3;  // answers, not speed
      if (constrained) {
        p.pitch_constrained = true;
        p.pitch_min_rad = -30.0 * kDeg;
        p.pitch_max_rad = 30.0 * kDeg;
      }
      const auto d = ctl::design_mpc(p);
      auto pd = p;
      pd.kkt_solver = ctl::KktSolver::dense;
      auto pm = p;
      pm.kkt_solver = ctl::KktSolver::mumps;
      ctl::MpcSolver dense(pd, d);
      ctl::MpcSolver mumps(pm, d);
      ctl::SolveRequest q;
      q.x0 = Eigen::Vector2d(0.45, 0.3);  // 26° and rising: the input bound (and the pitch range) are active
      q.disturbance = 0.02;
      q.target = ctl::steady_target(d, p, 40.0 * kDeg, q.disturbance);
      const auto od = dense.solve(q);
      const auto om = mumps.solve(q);
      INFO("constrained " << constrained << ", formulation " << static_cast<int>(form) << ", ipopt status "
                          << od.ipopt_status << " / " << om.ipopt_status << ", iterations " << od.iterations
                          << " / " << om.iterations);
      REQUIRE(ctl::usable(od.status));
      REQUIRE(ctl::usable(om.status));
      std::vector<double> ud(static_cast<std::size_t>(p.horizon)), um(ud.size());
      dense.inputs(ud);
      mumps.inputs(um);
      double worst = 0.0;
      for (std::size_t i = 0; i < ud.size(); ++i) worst = std::max(worst, std::abs(ud[i] - um[i]));
      // Both converge to the same optimum to Ipopt's tol (1e−8 on the scaled KKT error); 1e−5 V is far below
      // anything the 0.18° encoder or the amplifier can tell apart.
      CHECK(worst < 1e-5);
      CHECK(std::abs(od.iterations - om.iterations) <= 1);  // the same path, up to rounding
    }
  }
}
