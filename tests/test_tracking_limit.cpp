#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "aero2/eval/tracking_limit.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A frictionless double integrator: θ'' = u / 24, so full voltage (24 V) is 1 rad/s².
sim::PlantParams double_integrator() {
  sim::PlantParams p;
  p.model.gravity = 0.0;
  p.model.damping = 0.0;
  p.model.input_gain = 1.0 / 24.0;
  return p;
}

}  // namespace

TEST_CASE("The time-optimal transition of a double integrator is the closed-form bang-bang", "[limit]") {
  // Δ = 1 rad at 1 rad/s²: switch at √(Δ/a) = 1 s, arrive at 2 s; the error integral is Δ·√(Δ/a) = 1 rad·s
  // (5/6 of it before the switch, 1/6 after); θ = t²/2 crosses 10 % at √0.2 s and 90 % at 2 − √0.2 s.
  const auto b = eval::time_optimal_transition(double_integrator(), 24.0, 0.0, 1.0);
  CHECK(b.switch_time_s == Approx(1.0).margin(1e-6));
  CHECK(b.duration_s == Approx(2.0).margin(1e-6));
  CHECK(b.abs_error_integral_rad_s == Approx(1.0).margin(1e-6));
  CHECK(b.rise_time_s == Approx(2.0 - 2.0 * std::sqrt(0.2)).margin(1e-6));
  CHECK(b.peak_rate_rad_s == Approx(1.0).margin(1e-4));

  // Downwards and scaled: Δ = −4 rad at 0.5 rad/s² (12 V): √(4/0.5) = 2√2 s to the switch.
  const auto d = eval::time_optimal_transition(double_integrator(), 12.0, 1.0, -3.0);
  CHECK(d.switch_time_s == Approx(2.0 * std::sqrt(2.0)).margin(1e-6));
  CHECK(d.abs_error_integral_rad_s == Approx(4.0 * 2.0 * std::sqrt(2.0)).margin(1e-5));
}

TEST_CASE("A dead-zone slows the double integrator exactly as its reduced thrust says", "[limit]") {
  auto p = double_integrator();
  p.dead_zone_v = 12.0;  // 24 V gives the thrust of 12 V: 0.5 rad/s²
  const auto b = eval::time_optimal_transition(p, 24.0, 0.0, 1.0);
  CHECK(b.switch_time_s == Approx(std::sqrt(2.0)).margin(1e-6));
}

TEST_CASE("The 80-s profile's limit on the paper's model is about 2.20 degrees", "[limit]") {
  const sim::PlantParams paper;  // the paper's identified model, ±24 V
  const auto limit = eval::tracking_limit(paper, 24.0, rt::ReferenceProfile::paper_80s());
  REQUIRE(limit.transitions.size() == 7);
  CHECK(limit.mean_abs_error_rad / kDeg == Approx(2.20).epsilon(0.02));
  // Rise-time bounds of the steps from rest at 0: 0.25 / 0.36 / 0.50 / 0.70 s for 5 / 10 / 20 / 40°.
  const double targets[] = {5.0, 10.0, 20.0, 40.0};
  const double rise[] = {0.25, 0.36, 0.50, 0.70};
  for (int i = 0; i < 4; ++i) {
    const auto s = eval::time_optimal_transition(paper, 24.0, 0.0, targets[i] * kDeg);
    CHECK(s.rise_time_s == Approx(rise[i]).margin(0.01));
  }
  // A target that needs more than the voltage limit to hold is refused, not bounded.
  CHECK_THROWS_AS(eval::time_optimal_transition(paper, 5.0, 0.0, 40.0 * kDeg), std::invalid_argument);
}
