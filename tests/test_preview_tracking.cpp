#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "aero2/controllers/preview_tracking_controller.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/eval/preview_limit.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

double mean_abs_error_deg(const rt::VirtualRunResult& run) {
  std::vector<double> y;
  std::vector<double> r;
  for (const auto& s : run.samples) {
    y.push_back(s.pitch_rad / kDeg);
    r.push_back(s.reference_rad / kDeg);
  }
  return eval::mean_abs_error(y, r);
}

// A run as run_protocol_segment makes it, but without handing the played profile over as a preview.
rt::VirtualRunResult run_without_preview(const config::SystemConfig& config, ctl::Controller& controller,
                                         const rt::ReferenceProfile& profile) {
  controller.prepare(ctl::ExecutionMode::virtual_clock);
  auto backend = config::make_sim_backend(config);
  ctl::Controller* slots[] = {&controller};
  rt::ControlLoop loop(config.loop, *backend, slots, 0);
  backend->configure();
  backend->activate();
  auto run = rt::run_virtual(loop, profile);
  backend->deactivate();
  backend->cleanup();
  return run;
}

ctl::PreviewTrackingParams params(const config::SystemConfig& c) {
  ctl::PreviewTrackingParams p;
  p.fast = c.section<ctl::FastTrackingParams>("fast");
  return p;
}

}  // namespace

TEST_CASE("preview: on the paper's profile within 1.2x of the preview limit, far below fast", "[preview]") {
  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto profile = rt::ReferenceProfile::paper_80s();
  ctl::PreviewTrackingController preview(params(config));
  const auto run = eval::run_protocol_segment(config, preview, profile);
  REQUIRE_FALSE(run.faulted);
  REQUIRE(preview.has_plan());
  ctl::FastTrackingController fast(config.section<ctl::FastTrackingParams>("fast"));
  const auto fast_run = eval::run_protocol_segment(config, fast, profile);
  const auto limit = eval::preview_limit(config.sim.plant, config.loop.voltage_limit, profile);
  const double e = mean_abs_error_deg(run);
  const double e_fast = mean_abs_error_deg(fast_run);
  std::printf(
      "paper 80 s: preview %.3f°, fast %.3f°, preview limit %.3f° (plan at 93 %%: %.3f°, %.1f s wall)\n", e,
      e_fast, limit.replay_mean_abs_error_rad / kDeg, preview.plan_mean_abs_error_rad() / kDeg,
      preview.plan_solve_s());
  // Measured 0.823° against 0.730°: 1.13×; fast 2.33°.
  CHECK(e <= 1.2 * limit.replay_mean_abs_error_rad / kDeg);
  CHECK(e < 0.5 * e_fast);
}

TEST_CASE("preview: without a preview, or off it, it is fast", "[preview]") {
  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const rt::ReferenceProfile steps("steps", {{3.0, 0.0}, {4.0, 20.0 * kDeg}, {4.0, -10.0 * kDeg}});
  // No preview given (a set-point by hand): the same voltages as fast, tick for tick.
  ctl::PreviewTrackingController alone(params(config));
  ctl::FastTrackingController fast(config.section<ctl::FastTrackingParams>("fast"));
  const auto a = run_without_preview(config, alone, steps);
  const auto b = run_without_preview(config, fast, steps);
  REQUIRE(a.samples.size() == b.samples.size());
  double worst = 0.0;
  for (std::size_t i = 0; i < a.samples.size(); ++i) {
    worst = std::max(worst, std::abs(a.samples[i].voltage - b.samples[i].voltage));
  }
  CHECK(worst == 0.0);

  // A preview of one profile, then another one played (the operator's set-point is not the previewed one):
  // the plan is given up at the first departure, `fast` takes over bumplessly and settles on the set-point.
  ctl::PreviewTrackingController misled(params(config));
  ctl::ReferencePreview preview;
  preview.step_s = 0.01;
  for (int k = 0; k <= 1100; ++k) preview.reference_rad.push_back(k * 0.01 < 3.0 ? 0.0 : -30.0 * kDeg);
  misled.set_preview(preview);
  REQUIRE(misled.has_plan());
  const auto run = run_without_preview(config, misled, steps);
  REQUIRE_FALSE(run.faulted);
  CHECK_FALSE(misled.following_plan());
  const auto& last = run.samples.back();
  CHECK(std::abs(last.pitch_rad - last.reference_rad) / kDeg < 0.3);
}
