// Closed-loop behaviour of the MPC on the simulated plant (virtual clock, the loop core as in aero2-eval):
// acceptance bands, offset-free tracking under disturbances, soft state constraints, NMPC.
//
// The CPU budget per solve is lifted here (deadline_fraction): these tests check what the controller does,
// not how fast the CI machine is; aero2-mpc-bench measures the speed (docs/mpc.md).
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

config::SystemConfig load(const char* file) {
  auto c = config::load_system_config(file);
  c.edit_section<ctl::MpcParams>("mpc", [](ctl::MpcParams& p) {
    p.deadline_fraction = 1e3;
    p.max_iter = 500;
  });
  return c;
}

struct StepRun {
  eval::StepMetrics metrics;
  double peak_deg = 0.0;  // extreme of the true pitch in the step's direction
  double peak_rate_deg_s = 0.0;
  std::uint64_t fallbacks = 0;
  bool faulted = false;
};

StepRun run_step(const config::SystemConfig& c, const char* controller, double target_deg,
                 double before_s = 2.0, double after_s = 16.0) {
  const auto res = eval::run_protocol_segment(
      c, controller, rt::ReferenceProfile::step(target_deg * kDeg, before_s, after_s));
  StepRun out;
  out.fallbacks = res.fallbacks;
  out.faulted = res.faulted;
  std::vector<double> t, y, u;
  double prev = 0.0;
  for (const auto& s : res.samples) {
    t.push_back(s.time_s);
    y.push_back(s.pitch_rad / kDeg);
    u.push_back(s.voltage);
    const double truth = s.truth_pitch_rad / kDeg;
    out.peak_deg = target_deg >= 0 ? std::max(out.peak_deg, truth) : std::min(out.peak_deg, truth);
    out.peak_rate_deg_s = std::max(out.peak_rate_deg_s, std::abs(truth - prev) / c.loop.base_period_s);
    prev = truth;
  }
  out.metrics = eval::step_metrics(t, y, u, target_deg, before_s);
  return out;
}

}  // namespace

TEST_CASE("MPC on the default simulated plant meets the acceptance bands", "[mpc][closed_loop]") {
  const auto c = load(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto profile = eval::run_protocol_segment(c, "mpc", rt::ReferenceProfile::paper_80s());
  REQUIRE_FALSE(profile.faulted);
  std::vector<double> y, r;
  for (const auto& s : profile.samples) {
    y.push_back(s.pitch_rad / kDeg);
    r.push_back(s.reference_rad / kDeg);
  }
  const double mae = eval::mean_abs_error(y, r);
  std::printf("mpc profile mean |Δ| %.3f°, fallbacks %llu\n", mae,
              static_cast<unsigned long long>(profile.fallbacks));
  CHECK(mae >= 3.3);
  CHECK(mae <= 4.3);
  CHECK(profile.fallbacks == 0);
  // Four of the eight step targets (both signs, smallest and largest): same bands as the full protocol.
  for (double target : {5.0, -5.0, 40.0, -40.0}) {
    const auto s = run_step(c, "mpc", target);
    std::printf("mpc step %+5.0f: e=%+.3f Mp=%.2f tr=%.3f\n", target, s.metrics.steady_state_error,
                s.metrics.overshoot_pct, s.metrics.rise_time_s);
    CHECK_FALSE(s.faulted);
    CHECK(s.fallbacks == 0);
    CHECK(std::abs(s.metrics.steady_state_error) <= 0.3);
    CHECK(s.metrics.overshoot_pct <= 12.0);
    CHECK(s.metrics.rise_time_s >= 0.9);
    CHECK(s.metrics.rise_time_s <= 1.5);
  }
}

TEST_CASE("MPC tracks a target beyond the soft pitch range up to the limit and not past it, LQI overshoots",
          "[mpc][closed_loop]") {
  auto c = load(AERO2_SOURCE_DIR "/configs/sim.yaml");
  c.edit_section<ctl::MpcParams>("mpc", [](ctl::MpcParams& p) {
    p.pitch_constrained = true;
    p.pitch_min_rad = -30.0 * kDeg;
    p.pitch_max_rad = 30.0 * kDeg;
    p.formulation = ctl::MpcFormulation::sparse;
  });
  // Tolerance: the constraint acts on the observer's prediction of the output; the 0.18° encoder and the
  // linear model's error on the sin θ plant (absorbed by d̂ only with the observer's lag) let the true pitch
  // exceed the limit by a fraction of a degree in the transient (measured ≈ 0.6°).
  constexpr double kTolerance = 1.0;
  for (double target : {40.0, -40.0}) {
    const auto m = run_step(c, "mpc", target);
    const auto l = run_step(c, "lqi", target);
    std::printf(
        "soft range ±30°, target %+.0f: mpc peak %.2f° final %.2f° (fallbacks %llu); lqi peak %.2f°\n",
        target, m.peak_deg, m.metrics.y_final, static_cast<unsigned long long>(m.fallbacks), l.peak_deg);
    CHECK_FALSE(m.faulted);
    CHECK(std::abs(m.peak_deg) <= 30.0 + kTolerance);
    CHECK(std::abs(m.metrics.y_final) == Approx(30.0).margin(0.5));  // up to the limit
    CHECK(std::abs(l.peak_deg) >= 38.0);                             // LQI knows no limit: it goes to 40°
  }
}

TEST_CASE("MPC soft pitch-rate limit slows the step down", "[mpc][closed_loop]") {
  auto c = load(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto free = run_step(c, "mpc", 40.0);
  c.edit_section<ctl::MpcParams>("mpc", [](ctl::MpcParams& p) {
    p.rate_constrained = true;
    p.rate_limit_rad_s = 15.0 * kDeg;
    p.formulation = ctl::MpcFormulation::sparse;
  });
  const auto limited = run_step(c, "mpc", 40.0);
  std::printf("rate limit 15°/s: peak rate %.1f°/s (free %.1f°/s), final %.2f°\n", limited.peak_rate_deg_s,
              free.peak_rate_deg_s, limited.metrics.y_final);
  CHECK(free.peak_rate_deg_s > 25.0);
  // Tolerance as for the pitch range: the limit acts on the estimated rate; 0.18° in 2 ms is 90°/s of raw
  // difference noise, so the peak is taken on the true pitch.
  CHECK(limited.peak_rate_deg_s <= 15.0 * 1.2);
  CHECK(limited.metrics.y_final == Approx(40.0).margin(0.3));
}

TEST_CASE("MPC has zero steady-state error under a constant output disturbance", "[mpc][closed_loop]") {
  auto c = load(AERO2_SOURCE_DIR "/configs/sim.yaml");
  ctl::MpcController mpc(c.section<ctl::MpcParams>("mpc"));
  mpc.prepare(ctl::ExecutionMode::virtual_clock);
  const auto& d = mpc.design();
  // The prediction model itself as the plant, its output shifted by a constant (a miscalibrated encoder).
  const double d_true = 3.0 * kDeg;
  Eigen::Vector2d x = Eigen::Vector2d::Zero();
  ctl::ControlInput in;
  in.pitch_rad = x(0) + d_true;
  mpc.reset(in);
  double y = 0.0;
  for (int k = 0; k < 1500; ++k) {  // 30 s
    in.time_s = 0.02 * k;
    in.reference_rad = 15.0 * kDeg;
    in.pitch_rad = x(0) + d_true;
    const auto out = mpc.update(in);
    REQUIRE(out.status == ctl::UpdateStatus::ok);
    x = d.a * x + d.b * out.voltage;
    in.applied_voltage = out.voltage;
    y = x(0) + d_true;
  }
  CHECK(std::abs(y - 15.0 * kDeg) < 1e-6);
  CHECK(mpc.state_estimate()(2) == Approx(d_true).margin(1e-6));
}

TEST_CASE("MPC has zero steady-state error under beam imbalance", "[mpc][closed_loop]") {
  auto c = load(AERO2_SOURCE_DIR "/configs/sim.yaml");
  c.sim.plant.imbalance = 0.3;  // rad/s²: at 0 V the beam would rest at ≈ 21.5°
  for (double target : {20.0, -10.0}) {
    const auto s = run_step(c, "mpc", target, 5.0, 20.0);
    std::printf("imbalance 0.3: target %+.0f e∞ %+.3f°\n", target, s.metrics.steady_state_error);
    CHECK_FALSE(s.faulted);
    CHECK(std::abs(s.metrics.steady_state_error) <= 0.2);  // ≈ one encoder count (0.18°)
  }
}

TEST_CASE("NMPC (sin θ model, exact derivatives) tracks the large steps", "[mpc][closed_loop]") {
  const auto c = load(AERO2_SOURCE_DIR "/configs/sim-nmpc.yaml");
  for (double target : {40.0, -20.0}) {
    const auto s = run_step(c, "mpc", target);
    std::printf("nmpc step %+5.0f: e=%+.3f Mp=%.2f tr=%.3f fallbacks %llu\n", target,
                s.metrics.steady_state_error, s.metrics.overshoot_pct, s.metrics.rise_time_s,
                static_cast<unsigned long long>(s.fallbacks));
    CHECK_FALSE(s.faulted);
    CHECK(s.fallbacks == 0);
    CHECK(std::abs(s.metrics.steady_state_error) <= 0.3);
    CHECK(s.metrics.overshoot_pct <= 12.0);
  }
}
