#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "aero2/eval/preview_limit.hpp"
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
  p.stop_min_rad = -10.0;
  p.stop_max_rad = 10.0;
  return p;
}

}  // namespace

TEST_CASE("The preview limit of one step of a double integrator is a third of the no-preview one",
          "[limit][preview]") {
  // With the step known ahead, the optimal transition is the time-optimal bang-bang centred on the step: full
  // acceleration for √(Δ/a) before it, full braking for √(Δ/a) after. Each half errs by ∫₀^T a·s²/2 ds
  // = Δ·√(Δ/a)/6, so ∫|e| = Δ·√(Δ/a)/3 against Δ·√(Δ/a) without preview (test_tracking_limit.cpp).
  const double delta = 1.0;
  const rt::ReferenceProfile profile("step", {{5.0, 0.0}, {5.0, delta}});
  const auto no_preview = eval::tracking_limit(double_integrator(), 24.0, profile);
  REQUIRE(no_preview.mean_abs_error_rad * 10.0 == Approx(1.0).margin(1e-5));
  const auto lim = eval::preview_limit(double_integrator(), 24.0, profile);
  REQUIRE(lim.converged);
  std::printf("double integrator, 1 rad step: preview %.5f rad·s (transcription), %.5f (replay), in %.2f s\n",
              lim.mean_abs_error_rad * 10.0, lim.replay_mean_abs_error_rad * 10.0, lim.solve_s);
  // 10-ms nodes: the error of the trapezoid on a bang-bang is O(h), ≈ 1 % here.
  CHECK(lim.mean_abs_error_rad * 10.0 == Approx(1.0 / 3.0).epsilon(0.02));
  CHECK(lim.replay_mean_abs_error_rad * 10.0 == Approx(1.0 / 3.0).epsilon(0.02));
  // The LP on the (here exactly linear) model agrees.
  const auto lp = eval::linear_preview_limit(double_integrator(), 24.0, profile);
  REQUIRE(lp.converged);
  CHECK(lp.mean_abs_error_rad * 10.0 == Approx(1.0 / 3.0).epsilon(0.02));
}

TEST_CASE("The preview limit of the paper's profile is below today's step limit", "[limit][preview]") {
  const sim::PlantParams plant;  // the paper's model
  const auto profile = rt::ReferenceProfile::paper_80s();
  const auto no_preview = eval::tracking_limit(plant, 24.0, profile);
  const auto lim = eval::preview_limit(plant, 24.0, profile);
  REQUIRE(lim.converged);
  std::printf(
      "paper 80 s: no preview %.4f°, preview %.4f° (transcription) %.4f° (replay); %d iterations, %.2f s\n",
      no_preview.mean_abs_error_rad / kDeg, lim.mean_abs_error_rad / kDeg,
      lim.replay_mean_abs_error_rad / kDeg, lim.iterations, lim.solve_s);
  CHECK(no_preview.mean_abs_error_rad / kDeg == Approx(2.198).epsilon(0.02));  // unchanged (docs/limit.md)
  CHECK(lim.replay_mean_abs_error_rad < no_preview.mean_abs_error_rad);
  CHECK(lim.mean_abs_error_rad < no_preview.mean_abs_error_rad);
}
