// MPC design, Ipopt answers checked independently, observer, hand-off and configuration errors (docs/mpc.md).
#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "aero2/base/latest_value.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/controllers/mpc_design.hpp"
#include "aero2/controllers/mpc_solver.hpp"
#include "aero2/system/system_config.hpp"
#include "mpc_problem.hpp"  // the MPC leaf's private header (controllers/mpc/src)

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::string sim_yaml() {
  std::ifstream in(AERO2_SOURCE_DIR "/configs/sim.yaml");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// sim.yaml with one line replaced (the line must exist, so a renamed key fails the test loudly).
std::string sim_yaml_with(const std::string& old_text, const std::string& new_text) {
  std::string s = sim_yaml();
  const auto pos = s.find(old_text);
  REQUIRE(pos != std::string::npos);
  s.replace(pos, old_text.size(), new_text);
  return s;
}

// The condensed QP's gradient H U + g for a request, from the design matrices (independent of the TNLPs).
Eigen::VectorXd qp_gradient(const ctl::MpcDesign& d, const ctl::SolveRequest& q, const Eigen::VectorXd& u) {
  Eigen::VectorXd g = d.grad_x0 * q.x0 + d.grad_xss * q.target.x;
  g.array() += d.grad_uss * q.target.u;
  return d.hessian * u + g;
}

Eigen::VectorXd plan(const ctl::MpcSolver& s, int n) {
  std::vector<double> u(static_cast<std::size_t>(n));
  s.inputs(u);
  return Eigen::Map<Eigen::VectorXd>(u.data(), n);
}

ctl::MpcParams params_for(ctl::MpcFormulation f) {
  ctl::MpcParams p;  // defaults: the paper's MPC
  p.formulation = f;
  p.deadline_fraction = 1e3;  // these tests check answers, not speed
  p.max_iter = 500;
  return p;
}

}  // namespace

TEST_CASE("MPC design matches the reference values at Ts = 20 ms", "[mpc]") {
  const auto d = ctl::design_mpc(ctl::MpcParams{});
  CHECK(d.a(0, 0) == Approx(0.99984).margin(1e-5));
  CHECK(d.a(0, 1) == Approx(0.019989).margin(1e-6));
  CHECK(d.a(1, 0) == Approx(-0.016361).margin(1e-6));
  CHECK(d.a(1, 1) == Approx(0.99883).margin(1e-5));
  CHECK(d.b(0) == Approx(1.3635e-5).epsilon(1e-4));
  CHECK(d.b(1) == Approx(1.36324e-3).epsilon(1e-4));
  CHECK(d.k(0) == Approx(21.22).epsilon(0.002));
  CHECK(d.k(1) == Approx(26.20).epsilon(0.002));
  CHECK(d.p(0, 0) == Approx(460.8).epsilon(0.002));
  CHECK(d.p(0, 1) == Approx(160.0).epsilon(0.002));
  CHECK(d.p(1, 0) == Approx(160.0).epsilon(0.002));
  CHECK(d.p(1, 1) == Approx(194.6).epsilon(0.002));
  // P solves the DARE (MATLAB dlqr): P = A'PA − A'Pb (R + b'Pb)⁻¹ b'PA + Q.
  const Eigen::Matrix2d apa = d.a.transpose() * d.p * d.a;
  const Eigen::Vector2d apb = d.a.transpose() * d.p * d.b;
  const double s = d.r + d.b.dot(d.p * d.b);
  const Eigen::Matrix2d residual = apa - apb * apb.transpose() / s + d.q - d.p;
  CHECK(residual.cwiseAbs().maxCoeff() < 1e-9 * d.p.norm());
}

TEST_CASE("MPC steady-state target solves the paper's linear system", "[mpc]") {
  ctl::MpcParams p;
  const auto d = ctl::design_mpc(p);
  for (double r : {-0.7, 0.0, 0.35}) {
    for (double dist : {-0.05, 0.0, 0.02}) {
      const auto t = ctl::steady_target(d, p, r, dist);
      const Eigen::Vector2d eq = (Eigen::Matrix2d::Identity() - d.a) * t.x - d.b * t.u;
      CHECK(eq.norm() < 1e-12);
      CHECK(t.x(0) + dist == Approx(r).margin(1e-12));  // y = c'x_ss + d = r
    }
  }
  // NMPC: the true equilibrium u = (gravity / input_gain)·sin θ.
  p.prediction = ctl::MpcModel::nonlinear;
  const auto t = ctl::steady_target(d, p, 0.6, 0.0);
  CHECK(t.u == Approx(p.model.gravity * std::sin(0.6) / p.model.input_gain).epsilon(1e-12));
  const Eigen::Vector2d next = ctl::predict_state(d, ctl::MpcModel::nonlinear, t.x, t.u);
  CHECK((next - t.x).norm() < 1e-12);
}

TEST_CASE("MPC observer error poles are the configured ones, and it converges", "[mpc]") {
  ctl::MpcParams p;
  const auto d = ctl::design_mpc(p);
  std::vector<double> want;
  for (double pole : p.observer_poles) want.push_back(std::exp(pole * p.period_s));
  std::sort(want.begin(), want.end());
  for (int i = 0; i < 3; ++i)
    CHECK(d.observer_poles(i) == Approx(want[static_cast<std::size_t>(i)]).margin(1e-9));

  // Linear plant with a constant output disturbance, an input that keeps it moving, observer from zero.
  Eigen::Vector2d x(0.2, -0.1);
  const double d_true = 0.05;
  Eigen::Vector3d x_hat = Eigen::Vector3d::Zero();
  for (int k = 0; k < 250; ++k) {  // 5 s; slowest error pole e^{−5·5} ≈ 1e−11
    const double u = 3.0 * std::sin(0.07 * k);
    const double y = x(0) + d_true;
    x_hat = ctl::observer_step(d, ctl::MpcModel::linear, x_hat, u, y);
    x = d.a * x + d.b * u;
  }
  CHECK(std::abs(x_hat(0) - x(0)) < 1e-6);
  CHECK(std::abs(x_hat(1) - x(1)) < 1e-6);
  CHECK(std::abs(x_hat(2) - d_true) < 1e-6);
}

TEST_CASE("MPC Kalman observer: the gain comes from the filter Riccati equation", "[mpc]") {
  ctl::MpcParams p;
  p.observer = ctl::ObserverMethod::kalman;
  const auto d = ctl::design_mpc(p);
  // Independent check: iterate the Riccati recursion of the predictor to its fixed point and compare gains.
  Eigen::Matrix3d a = Eigen::Matrix3d::Identity();
  a.topLeftCorner<2, 2>() = d.a;
  const Eigen::RowVector3d c(1.0, 0.0, 1.0);
  const Eigen::Matrix3d w =
      Eigen::Vector3d(p.process_noise[0], p.process_noise[1], p.process_noise[2]).asDiagonal();
  Eigen::Matrix3d sigma = Eigen::Matrix3d::Identity() * 1e-3;
  Eigen::Vector3d gain = Eigen::Vector3d::Zero();
  for (int i = 0; i < 200000; ++i) {
    const double s = (c * sigma * c.transpose())(0, 0) + p.measurement_noise;
    gain = a * sigma * c.transpose() / s;
    sigma = a * sigma * a.transpose() - gain * s * gain.transpose() + w;
  }
  CHECK((gain - d.observer_gain).norm() < 1e-6 * gain.norm());
  CHECK(d.observer_poles(2) < 1.0);
}

TEST_CASE("MPC without active bounds: Ipopt equals the Eigen optimum and the dlqr law", "[mpc]") {
  for (auto form : {ctl::MpcFormulation::condensed, ctl::MpcFormulation::sparse}) {
    const auto p = params_for(form);
    const auto d = ctl::design_mpc(p);
    ctl::MpcSolver solver(p, d);
    ctl::SolveRequest q;
    q.x0 = Eigen::Vector2d(0.12, -0.05);
    q.target = ctl::steady_target(d, p, 0.2, 0.01);
    q.disturbance = 0.01;
    // The unconstrained optimum of ½UᵀHU + gᵀU, computed directly.
    Eigen::VectorXd g = d.grad_x0 * q.x0 + d.grad_xss * q.target.x;
    g.array() += d.grad_uss * q.target.u;
    const Eigen::VectorXd u_star = -d.hessian.ldlt().solve(g);
    REQUIRE(u_star.cwiseAbs().maxCoeff() < p.input_limit - 1.0);  // really no bound active
    const auto out = solver.solve(q);
    REQUIRE(ctl::usable(out.status));
    const Eigen::VectorXd u = plan(solver, p.horizon);
    INFO("formulation " << static_cast<int>(form) << " max |ΔU| " << (u - u_star).cwiseAbs().maxCoeff());
    CHECK((u - u_star).cwiseAbs().maxCoeff() < 1e-6);
    // With P from the DARE, the first input of the unconstrained finite-horizon problem is the LQR law.
    const double lqr = q.target.u - d.k.dot(q.x0 - q.target.x);
    CHECK(out.u0 == Approx(lqr).margin(1e-6));
  }
}

TEST_CASE("MPC with active bounds: Ipopt's answer meets the projected-gradient optimality conditions",
          "[mpc]") {
  for (auto form : {ctl::MpcFormulation::condensed, ctl::MpcFormulation::sparse}) {
    const auto p = params_for(form);
    const auto d = ctl::design_mpc(p);
    ctl::MpcSolver solver(p, d);
    struct Case {
      double theta, omega, reference;
    };
    for (const Case& c : {Case{-0.7, -0.2, 0.7}, Case{0.7, 0.3, -0.7}, Case{-0.2, -1.5, 0.6}}) {
      const double start = c.theta;
      ctl::SolveRequest q;
      q.x0 = Eigen::Vector2d(c.theta, c.omega);
      q.target = ctl::steady_target(d, p, c.reference, 0.0);
      const auto out = solver.solve(q);
      REQUIRE(ctl::usable(out.status));
      const Eigen::VectorXd u = plan(solver, p.horizon);
      const Eigen::VectorXd grad = qp_gradient(d, q, u);
      const double lim = p.input_limit;
      int active = 0;
      double kkt = 0.0;  // ‖U − Π(U − ∇f)‖∞, zero exactly at a solution of the box-constrained QP
      for (int i = 0; i < p.horizon; ++i) {
        const double projected = std::clamp(u(i) - grad(i), -lim, lim);
        kkt = std::max(kkt, std::abs(u(i) - projected));
        if (std::abs(std::abs(u(i)) - lim) < 1e-6) ++active;
        CHECK(std::abs(u(i)) <= lim * (1.0 + 1e-7));  // Ipopt's bound_relax_factor is 1e-8
      }
      INFO("formulation " << static_cast<int>(form) << " start " << start << " active " << active << " kkt "
                          << kkt);
      CHECK(active >= 3);  // the case is really constrained
      CHECK(kkt < 1e-6 * std::max(1.0, grad.cwiseAbs().maxCoeff()) + 1e-6);
    }
  }
}

TEST_CASE("MPC formulations agree, and the soft pitch range holds in the plan", "[mpc]") {
  auto p = params_for(ctl::MpcFormulation::sparse);
  p.pitch_constrained = true;
  p.pitch_min_rad = -30.0 * kDeg;
  p.pitch_max_rad = 30.0 * kDeg;
  auto pc = p;
  pc.formulation = ctl::MpcFormulation::condensed;
  const auto d = ctl::design_mpc(p);
  ctl::MpcSolver sparse(p, d);
  ctl::MpcSolver condensed(pc, d);
  ctl::SolveRequest q;
  q.x0 = Eigen::Vector2d(0.45, 0.3);  // 26° and rising at 17°/s: unconstrained, it would overshoot 30°
  q.disturbance = 0.02;
  q.target = ctl::steady_target(d, p, 40.0 * kDeg, q.disturbance);  // clamped to the range
  CHECK(q.target.x(0) + q.disturbance == Approx(30.0 * kDeg - p.target_margin_rad).margin(1e-12));
  REQUIRE(ctl::usable(sparse.solve(q).status));
  REQUIRE(ctl::usable(condensed.solve(q).status));
  std::vector<double> xs(static_cast<std::size_t>(2 * p.horizon)), xc(xs.size());
  sparse.states(xs);
  condensed.states(xc);
  double peak = -1.0;
  for (int j = 0; j < p.horizon; ++j)
    peak = std::max(peak, xs[static_cast<std::size_t>(2 * j)] + q.disturbance);
  CHECK(peak <= p.pitch_max_rad + 1e-6);        // the output stays inside the range …
  CHECK(peak >= p.pitch_max_rad - 2.0 * kDeg);  // … and the plan does go up to it
  CHECK(sparse.max_slack() < 1e-6);             // feasible: the exact penalty leaves no slack
  CHECK((plan(sparse, p.horizon) - plan(condensed, p.horizon)).cwiseAbs().maxCoeff() < 1e-4);
}

TEST_CASE("NMPC: the sparse problem's exact derivatives match finite differences", "[mpc]") {
  auto p = params_for(ctl::MpcFormulation::sparse);
  p.prediction = ctl::MpcModel::nonlinear;
  p.horizon = 8;
  p.pitch_constrained = true;
  p.pitch_min_rad = -0.8;
  p.pitch_max_rad = 0.8;
  p.rate_constrained = true;
  p.rate_limit_rad_s = 1.0;
  const auto d = ctl::design_mpc(p);
  Ipopt::SmartPtr<ctl::SparseMpcProblem> prob = new ctl::SparseMpcProblem(p, d);
  ctl::SolveRequest q;
  q.x0 = Eigen::Vector2d(0.4, -0.2);
  q.target = ctl::steady_target(d, p, 0.5, 0.03);
  q.disturbance = 0.03;
  prob->set_request(q);
  Ipopt::Index n = 0, m = 0, nj = 0, nh = 0;
  Ipopt::TNLP::IndexStyleEnum style{};
  REQUIRE(prob->get_nlp_info(n, m, nj, nh, style));
  std::vector<double> x(static_cast<std::size_t>(n));
  for (Ipopt::Index i = 0; i < n; ++i) x[static_cast<std::size_t>(i)] = 0.3 * std::sin(1.7 * i + 0.4) + 0.1;
  std::vector<double> lambda(static_cast<std::size_t>(m));
  for (Ipopt::Index i = 0; i < m; ++i) lambda[static_cast<std::size_t>(i)] = std::cos(0.9 * i);
  std::vector<Ipopt::Index> jr(static_cast<std::size_t>(nj)), jc(jr.size()), hr(static_cast<std::size_t>(nh)),
      hc(hr.size());
  std::vector<double> jv(jr.size()), hv(hr.size());
  REQUIRE(prob->eval_jac_g(n, x.data(), true, m, nj, jr.data(), jc.data(), nullptr));
  REQUIRE(prob->eval_jac_g(n, x.data(), true, m, nj, nullptr, nullptr, jv.data()));
  REQUIRE(prob->eval_h(n, x.data(), true, 1.0, m, lambda.data(), true, nh, hr.data(), hc.data(), nullptr));
  REQUIRE(prob->eval_h(n, x.data(), true, 0.7, m, lambda.data(), true, nh, nullptr, nullptr, hv.data()));
  Eigen::MatrixXd jac = Eigen::MatrixXd::Zero(m, n), hess = Eigen::MatrixXd::Zero(n, n);
  for (std::size_t k = 0; k < jv.size(); ++k) jac(jr[k], jc[k]) += jv[k];
  for (std::size_t k = 0; k < hv.size(); ++k) {
    REQUIRE(hr[k] >= hc[k]);  // lower triangle
    hess(hr[k], hc[k]) += hv[k];
    if (hr[k] != hc[k]) hess(hc[k], hr[k]) += hv[k];
  }
  // ∇L = 0.7 ∇f + Σ λ ∇g, differentiated numerically (central differences).
  auto grad_lagrangian = [&](std::vector<double> at) {
    std::vector<double> gf(static_cast<std::size_t>(n)), gj(jv.size());
    prob->eval_grad_f(n, at.data(), true, gf.data());
    prob->eval_jac_g(n, at.data(), true, m, nj, nullptr, nullptr, gj.data());
    Eigen::VectorXd out = 0.7 * Eigen::Map<Eigen::VectorXd>(gf.data(), n);
    for (std::size_t k = 0; k < gj.size(); ++k) out(jc[k]) += lambda[static_cast<std::size_t>(jr[k])] * gj[k];
    return out;
  };
  const double h = 1e-6;
  double jac_err = 0.0, hess_err = 0.0, grad_err = 0.0;
  for (Ipopt::Index i = 0; i < n; ++i) {
    auto xp = x, xm = x;
    xp[static_cast<std::size_t>(i)] += h;
    xm[static_cast<std::size_t>(i)] -= h;
    std::vector<double> gp(static_cast<std::size_t>(m)), gm(gp.size());
    prob->eval_g(n, xp.data(), true, m, gp.data());
    prob->eval_g(n, xm.data(), true, m, gm.data());
    for (Ipopt::Index r = 0; r < m; ++r) {
      const double fd = (gp[static_cast<std::size_t>(r)] - gm[static_cast<std::size_t>(r)]) / (2 * h);
      jac_err = std::max(jac_err, std::abs(fd - jac(r, i)));
    }
    double fp = 0.0, fm = 0.0;
    prob->eval_f(n, xp.data(), true, fp);
    prob->eval_f(n, xm.data(), true, fm);
    std::vector<double> gf(static_cast<std::size_t>(n));
    prob->eval_grad_f(n, x.data(), true, gf.data());
    grad_err = std::max(grad_err, std::abs((fp - fm) / (2 * h) - gf[static_cast<std::size_t>(i)]) /
                                      (1.0 + std::abs(gf[static_cast<std::size_t>(i)])));
    const Eigen::VectorXd col = (grad_lagrangian(xp) - grad_lagrangian(xm)) / (2 * h);
    hess_err = std::max(
        hess_err, (col - hess.col(i)).cwiseAbs().maxCoeff() / (1.0 + hess.col(i).cwiseAbs().maxCoeff()));
  }
  CHECK(jac_err < 1e-7);
  CHECK(grad_err < 1e-6);
  CHECK(hess_err < 1e-5);
}

TEST_CASE("MPC hand-off mailbox: never torn, newest value wins", "[mpc]") {
  struct Pair {
    std::uint64_t a = 0;
    std::uint64_t b = 0;  // always ~a when consistent
  };
  base::LatestValue<Pair> box;
  Pair got;
  CHECK_FALSE(box.fetch(got));
  box.publish(Pair{1, ~1ULL});
  box.publish(Pair{2, ~2ULL});
  REQUIRE(box.fetch(got));
  CHECK(got.a == 2);
  CHECK_FALSE(box.fetch(got));  // nothing new, the last value stays
  CHECK(got.a == 2);

  std::atomic<bool> done{false};
  std::thread producer([&] {
    for (std::uint64_t i = 3; i < 300000; ++i) box.publish(Pair{i, ~i});
    done.store(true);
  });
  std::uint64_t last = 2, torn = 0, backwards = 0;
  while (!done.load()) {
    if (box.fetch(got)) {
      if (got.b != ~got.a) ++torn;
      if (got.a < last) ++backwards;
      last = got.a;
    }
  }
  producer.join();
  box.fetch(got);
  CHECK(torn == 0);
  CHECK(backwards == 0);
  CHECK(got.a == 299999);
}

TEST_CASE("MPC in real_time mode: the worker's plan is applied at the next update, as in virtual time",
          "[mpc]") {
  auto p = params_for(ctl::MpcFormulation::condensed);
  ctl::MpcController virt(p);
  ctl::MpcController real(p);
  virt.prepare(ctl::ExecutionMode::virtual_clock);
  real.prepare(ctl::ExecutionMode::real_time);
  ctl::ControlInput in;
  virt.reset(in);
  real.reset(in);
  const auto design = virt.design();
  Eigen::Vector2d x = Eigen::Vector2d::Zero();  // a linear plant stepped at the controller's period
  for (int k = 0; k < 40; ++k) {
    in.time_s = 0.02 * k;
    in.reference_rad = 20.0 * kDeg;
    in.pitch_rad = x(0);
    const auto a = virt.update(in);
    const auto b = real.update(in);
    REQUIRE(a.status == ctl::UpdateStatus::ok);
    REQUIRE(b.status == ctl::UpdateStatus::ok);
    CHECK(a.voltage == Approx(b.voltage).margin(1e-9));
    REQUIRE(real.wait_for_solver(30.0));  // generous: a loaded CI machine
    x = design.a * x + design.b * a.voltage;
    in.applied_voltage = a.voltage;
  }
  CHECK(real.fallback_count() == 0);
  // A second update before the worker can have answered: the RT side does not wait, it falls back.
  (void)real.update(in);
  const auto late = real.update(in);
  CHECK(late.status == ctl::UpdateStatus::fallback);
  CHECK(real.fallback_count() == 1);
  CHECK(real.solve_stats().late >= 1);
}

TEST_CASE("MPC fallback: a failing solve applies the saturated terminal-LQR law and is counted", "[mpc]") {
  auto p = params_for(ctl::MpcFormulation::condensed);
  p.max_iter = 1;  // Ipopt cannot converge in one iteration away from the optimum
  ctl::MpcController c(p);
  c.prepare(ctl::ExecutionMode::virtual_clock);
  ctl::ControlInput in;
  c.reset(in);
  in.reference_rad = 40.0 * kDeg;
  (void)c.update(in);  // k = 0: holds the applied voltage, posts the first solve
  const Eigen::Vector3d x_hat = c.state_estimate();
  const auto target = c.target();
  const auto out = c.update(in);
  CHECK(out.status == ctl::UpdateStatus::fallback);
  const double expected = std::clamp(target.u - c.design().k.dot(x_hat.head<2>() - target.x), -24.0, 24.0);
  CHECK(out.voltage == Approx(expected).margin(1e-12));
  CHECK(c.fallback_count() == 1);
  CHECK(c.solve_stats().iteration_limit >= 1);

  // The same with a CPU budget no solve can meet.
  auto q = params_for(ctl::MpcFormulation::condensed);
  q.deadline_fraction = 1e-4;  // 2 µs
  q.virtual_clock_cpu_budget = true;
  ctl::MpcController d(q);
  d.prepare(ctl::ExecutionMode::virtual_clock);
  d.reset(in);
  for (int k = 0; k < 5; ++k) (void)d.update(in);
  CHECK(d.fallback_count() == 4);
  CHECK(d.solve_stats().deadline == 5);
}

// Beside sim.yaml, so that the files it names relative to its folder (the PPO policy) resolve.
const char* const kBadMpcYaml = AERO2_SOURCE_DIR "/configs/bad-mpc.yaml";

TEST_CASE("MPC configuration: the paper's values load, bad values are start-up errors", "[mpc][config]") {
  const auto names = config::controller_names();
  const auto lqi = std::find(names.begin(), names.end(), "lqi");
  const auto mpc = std::find(names.begin(), names.end(), "mpc");
  REQUIRE(mpc != names.end());
  CHECK(lqi < mpc);
  const auto ppo = std::find(names.begin(), names.end(), "ppo");
  if (ppo != names.end()) CHECK(mpc < ppo);

  const auto c = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  CHECK(c.section<ctl::MpcParams>("mpc").horizon == 60);
  CHECK(c.section<ctl::MpcParams>("mpc").period_s == Approx(0.02));
  CHECK(c.section<ctl::MpcParams>("mpc").q(0, 0) == 10.0);
  CHECK(c.section<ctl::MpcParams>("mpc").q(1, 1) == 1.0);
  CHECK(c.section<ctl::MpcParams>("mpc").r == 0.01);
  CHECK(c.section<ctl::MpcParams>("mpc").input_limit == 24.0);
  CHECK(c.section<ctl::MpcParams>("mpc").prediction == ctl::MpcModel::linear);
  CHECK_FALSE(c.section<ctl::MpcParams>("mpc").pitch_constrained);
  const auto n = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim-nmpc.yaml");
  CHECK(n.section<ctl::MpcParams>("mpc").prediction == ctl::MpcModel::nonlinear);
  CHECK(n.section<ctl::MpcParams>("mpc").formulation == ctl::MpcFormulation::sparse);
  CHECK(config::make_controller(n, "mpc")->name() == "nmpc");

  struct Bad {
    const char* old_text;
    const char* new_text;
    const char* key;
  };
  const Bad bad[] = {
      {"    horizon: 60", "    horizon: 0", "horizon"},
      {"    Q: [10, 1]", "    Q: [10, -1]", "Q"},
      {"    Q: [10, 1]", "    Q: [1, 2, 3, 1]", "Q"},
      {"    R: 0.01", "    R: 0", "R"},
      {"    R: 0.01", "    R: -0.01", "R"},
      {"      slack_weights: [1000, 1000]",
       "      pitch_range_deg: [30, 10]\n      slack_weights: [1000, 1000]", "pitch_range_deg"},
      {"      slack_weights: [1000, 1000]",
       "      pitch_range_deg: [10, 30]\n      slack_weights: [1000, 1000]", "pitch_range_deg"},
      {"      slack_weights: [1000, 1000]",
       "      pitch_range_deg: [-70, 70]\n      slack_weights: [1000, 1000]", "pitch_range_deg"},
      {"      slack_weights: [1000, 1000]",
       "      pitch_rate_limit_deg_s: 0\n      slack_weights: [1000, 1000]", "pitch_rate_limit_deg_s"},
      {"      slack_weights: [1000, 1000]", "      slack_weights: [0, 1000]", "slack_weights"},
      {"    R: 0.01", "    R: 0.01\n    input_limit: 30", "input_limit"},
      {"    R: 0.01", "    R: 0.01\n    input_limit: 0", "input_limit"},
      {"      poles: [-5, -6, -7]", "      poles: [-5, 6, -7]", "poles"},
      {"      formulation: auto ", "      formulation: bogus ", "formulation"},
      {"    horizon: 60", "    horizon: 60\n    horizn: 60", "horizn"},
      // rt.priority is 80 in sim.yaml: a solver thread at 90 could preempt the loop.
      {"      mu_strategy: adaptive", "      mu_strategy: adaptive\n      thread_priority: 90",
       "thread_priority"},
  };
  for (const auto& b : bad) {
    const std::string text = sim_yaml_with(b.old_text, b.new_text);
    INFO(b.new_text);
    try {
      (void)config::load_system_config_string(text, kBadMpcYaml);
      FAIL("no ConfigError");
    } catch (const config::ConfigError& e) {
      const std::string what = e.what();
      INFO(what);
      CHECK(what.find(kBadMpcYaml) != std::string::npos);
      CHECK(what.find(b.key) != std::string::npos);
    }
  }
  // NMPC needs the sparse formulation: asking for condensed explicitly is an error.
  std::string nmpc_condensed = sim_yaml_with("    model: linear ", "    model: nonlinear # ");
  nmpc_condensed.replace(nmpc_condensed.find("formulation: auto"), 17, "formulation: condensed");
  CHECK_THROWS_AS(config::load_system_config_string(nmpc_condensed, kBadMpcYaml), config::ConfigError);
}
