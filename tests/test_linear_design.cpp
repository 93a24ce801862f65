// Riccati solutions and discretisation checked against independent computations: the equations' residuals,
// a fixed-point iteration of the discrete Riccati equation, and the reference values of the paper's design
// (docs/lqi.md, docs/mpc.md).
#include <catch2/catch.hpp>
#include <cmath>

#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/lqi_controller.hpp"

using namespace aero2::ctl;

TEST_CASE("ZOH discretisation at 20 ms matches the reference values", "[design]") {
  const auto c = linearised_pitch_model(aero2::sim::PitchModel{});
  const auto d = discretise_zoh(c, 0.02);
  CHECK(d.a(0, 0) == Approx(0.99984).margin(1e-5));
  CHECK(d.a(0, 1) == Approx(0.019989).margin(1e-6));
  CHECK(d.a(1, 0) == Approx(-0.016361).margin(1e-6));
  CHECK(d.a(1, 1) == Approx(0.99883).margin(1e-5));
  CHECK(d.b(0, 0) == Approx(1.3635e-5).epsilon(1e-3));
  CHECK(d.b(1, 0) == Approx(1.36324e-3).epsilon(1e-4));
}

TEST_CASE("continuous Riccati solution satisfies the equation and gives the LQI poles", "[design][lqi]") {
  LqiController lqi(LqiParams{});
  const auto poles = lqi.closed_loop_poles();
  // Reference: −1.82 ± 2.26j, −2.57.
  int complex_found = 0;
  bool real_found = false;
  for (Eigen::Index i = 0; i < poles.size(); ++i) {
    if (std::abs(poles(i).imag()) > 1e-6) {
      CHECK(poles(i).real() == Approx(-1.82).margin(0.01));
      CHECK(std::abs(poles(i).imag()) == Approx(2.26).margin(0.01));
      ++complex_found;
    } else {
      CHECK(poles(i).real() == Approx(-2.57).margin(0.01));
      real_found = true;
    }
  }
  CHECK(complex_found == 2);
  CHECK(real_found);

  Eigen::MatrixXd a(3, 3), b(3, 1), q = Eigen::Vector3d(10, 1, 100).asDiagonal(), r(1, 1);
  a << 0, 1, 0, -0.8185, -0.0503, 0, -1, 0, 0;
  b << 0, 0.0682, 0;
  r << 0.001;
  const Eigen::MatrixXd x = solve_care(a, b, q, r);
  const Eigen::MatrixXd residual = a.transpose() * x + x * a - x * b * r.inverse() * b.transpose() * x + q;
  CHECK(residual.cwiseAbs().maxCoeff() < 1e-6 * x.cwiseAbs().maxCoeff());
  CHECK(is_positive_definite(x));
}

TEST_CASE("discrete Riccati: SLICOT agrees with value iteration and the reference dlqr", "[design]") {
  const auto d = discretise_zoh(linearised_pitch_model(aero2::sim::PitchModel{}), 0.02);
  Eigen::MatrixXd q = Eigen::Vector2d(10, 1).asDiagonal();
  Eigen::MatrixXd r(1, 1);
  r << 0.01;
  Eigen::MatrixXd p;
  const Eigen::MatrixXd k = dlqr_gain(d.a, d.b, q, r, &p);
  CHECK(k(0, 0) == Approx(21.22).epsilon(0.002));
  CHECK(k(0, 1) == Approx(26.20).epsilon(0.002));
  CHECK(p(0, 0) == Approx(460.8).epsilon(0.002));
  CHECK(p(0, 1) == Approx(160.0).epsilon(0.002));
  CHECK(p(1, 1) == Approx(194.6).epsilon(0.002));
  // Independent: iterate X ← A'XA − A'XB(R + B'XB)⁻¹B'XA + Q to convergence.
  Eigen::MatrixXd x = q;
  for (int i = 0; i < 200000; ++i) {
    const Eigen::MatrixXd s = r + d.b.transpose() * x * d.b;
    const Eigen::MatrixXd next =
        d.a.transpose() * x * d.a - d.a.transpose() * x * d.b * s.inverse() * d.b.transpose() * x * d.a + q;
    if ((next - x).cwiseAbs().maxCoeff() < 1e-12) {
      x = next;
      break;
    }
    x = next;
  }
  CHECK((x - p).cwiseAbs().maxCoeff() < 1e-6 * p.cwiseAbs().maxCoeff());
}

TEST_CASE("observer pole placement puts the error eigenvalues where asked", "[design]") {
  const auto d = discretise_zoh(linearised_pitch_model(aero2::sim::PitchModel{}), 0.002);
  const std::vector<double> poles{0.9, 0.95};
  const Eigen::VectorXd l = place_observer(d.a, d.c.row(0), poles);
  const Eigen::MatrixXd err = d.a - l * d.c.row(0);
  auto eig = err.eigenvalues();
  std::vector<double> got{eig(0).real(), eig(1).real()};
  std::sort(got.begin(), got.end());
  CHECK(got[0] == Approx(0.9).margin(1e-9));
  CHECK(got[1] == Approx(0.95).margin(1e-9));
  Eigen::MatrixXd unobservable(2, 2);
  unobservable << 1, 0, 0, 1;
  Eigen::RowVectorXd c(2);
  c << 1, 0;
  CHECK_THROWS_AS(place_observer(unobservable, c, poles), DesignError);
}

TEST_CASE("Riccati rejects indefinite weights and unstabilisable models", "[design]") {
  Eigen::MatrixXd a(2, 2), b(2, 1), q = Eigen::Matrix2d::Identity(), r(1, 1);
  a << 0, 1, 0, 0;
  b << 0, 1;
  r << -1;
  CHECK_THROWS_AS(solve_care(a, b, q, r), DesignError);
  r << 1;
  Eigen::MatrixXd bad_q(2, 2);
  bad_q << 1, 0, 0, -1;
  CHECK_THROWS_AS(solve_care(a, b, bad_q, r), DesignError);
  Eigen::MatrixXd unstable(2, 2);
  unstable << 1, 0, 0, 1;  // B does not reach the second unstable mode
  Eigen::MatrixXd b1(2, 1);
  b1 << 1, 0;
  CHECK_THROWS_AS(solve_care(unstable, b1, q, r), DesignError);
}
