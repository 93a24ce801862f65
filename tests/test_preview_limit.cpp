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

TEST_CASE("The preview limit of one step of a double integrator is below a third of the no-preview one",
          "[limit][preview]") {
  // With the step known ahead, the time-optimal bang-bang centred on the step (full acceleration for √(Δ/a)
  // before it, full braking for √(Δ/a) after) errs by Δ·√(Δ/a)/3, against Δ·√(Δ/a) without preview
  // (test_tracking_limit.cpp). It is feasible, so the optimum is at most that; the optimum found is lower
  // still (it first backs away from the step for a longer run-up: 0.3286 rad·s at 5 ms), and the exact LP of
  // this linear model, a different discretisation, agrees with the transcription to 1 %.
  const double delta = 1.0;
  const rt::ReferenceProfile profile("step", {{5.0, 0.0}, {5.0, delta}});
  const auto no_preview = eval::tracking_limit(double_integrator(), 24.0, profile);
  REQUIRE(no_preview.mean_abs_error_rad * 10.0 == Approx(1.0).margin(1e-5));
  const auto lim = eval::preview_limit(double_integrator(), 24.0, profile);
  REQUIRE(lim.converged);
  const auto lp = eval::linear_preview_limit(double_integrator(), 24.0, profile);
  REQUIRE(lp.converged);
  std::printf("double integrator, 1 rad step: preview %.5f rad·s (transcription), %.5f (replay), LP %.5f\n",
              lim.mean_abs_error_rad * 10.0, lim.replay_mean_abs_error_rad * 10.0,
              lp.mean_abs_error_rad * 10.0);
  CHECK(lim.replay_mean_abs_error_rad * 10.0 <= 1.0 / 3.0 + 1e-3);
  CHECK(lim.replay_mean_abs_error_rad * 10.0 > 0.3);
  CHECK(lim.mean_abs_error_rad == Approx(lp.mean_abs_error_rad).epsilon(0.01));
  CHECK(lim.replay_mean_abs_error_rad == Approx(lim.mean_abs_error_rad).epsilon(0.01));
}

TEST_CASE("The LP on the linear model agrees with the nonlinear preview limit on a sine",
          "[limit][preview]") {
  // 0.5 Hz ±15°: more than the voltage can follow (A·(ω² − g) = 2.37 rad/s² > b·u_max = 1.64 rad/s²), so the
  // limit is large (1.24°). The models differ by g·(θ − sin θ) ≤ g·θ³/6 = 0.0024 rad/s² at 15°, 0.15 % of the
  // input's authority: the two optima agree to 1 %, and the LP's voltage replayed on the nonlinear plant
  // cannot beat the nonlinear optimum (beyond the 0.1 % of the discretisations).
  const sim::PlantParams plant;
  const rt::ReferenceProfile sine("sine", {rt::ReferenceSegment::sine(20.0, 0.0, 15.0 * kDeg, 0.5)});
  const auto nlp = eval::preview_limit(plant, 24.0, sine);
  const auto lp = eval::linear_preview_limit(plant, 24.0, sine);
  REQUIRE(nlp.converged);
  REQUIRE(lp.converged);
  std::printf(
      "sine 0.5 Hz ±15°: NLP %.4f° (replay %.4f°), LP %.4f° (its voltage on the nonlinear plant %.4f°)\n",
      nlp.mean_abs_error_rad / kDeg, nlp.replay_mean_abs_error_rad / kDeg, lp.mean_abs_error_rad / kDeg,
      lp.replay_mean_abs_error_rad / kDeg);
  CHECK(nlp.replay_mean_abs_error_rad / kDeg == Approx(1.235).epsilon(0.01));
  CHECK(lp.mean_abs_error_rad == Approx(nlp.mean_abs_error_rad).epsilon(0.01));
  CHECK(lp.replay_mean_abs_error_rad >= 0.999 * nlp.replay_mean_abs_error_rad);
  // The transcription's step: 5 ms moves the optimum by less than 0.5 % (docs/limit.md).
  eval::PreviewLimitOptions fine;
  fine.step_s = 0.005;
  const auto nlp5 = eval::preview_limit(plant, 24.0, sine, fine);
  CHECK(nlp5.replay_mean_abs_error_rad == Approx(nlp.replay_mean_abs_error_rad).epsilon(0.005));
}

TEST_CASE("The preview limit of the paper's profile is below today's step limit", "[limit][preview]") {
  const sim::PlantParams plant;  // the paper's model
  const auto profile = rt::ReferenceProfile::paper_80s();
  const auto no_preview = eval::tracking_limit(plant, 24.0, profile);
  const auto lim = eval::preview_limit(plant, 24.0, profile);
  REQUIRE(lim.converged);
  std::printf(
      "paper 80 s: no preview %.4f°, preview %.4f° (transcription) %.4f° (replay); %d iterations, %.2f s "
      "CPU\n",
      no_preview.mean_abs_error_rad / kDeg, lim.mean_abs_error_rad / kDeg,
      lim.replay_mean_abs_error_rad / kDeg, lim.iterations, lim.solve_cpu_s);
  CHECK(no_preview.mean_abs_error_rad / kDeg == Approx(2.198).epsilon(0.02));  // unchanged (docs/limit.md)
  CHECK(lim.replay_mean_abs_error_rad < no_preview.mean_abs_error_rad);
  CHECK(lim.mean_abs_error_rad < no_preview.mean_abs_error_rad);
}
