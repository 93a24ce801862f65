// The near-time-optimal tracking controller ("fast") against the physical limit of the configured plant:
// the acceptance lines of the issue that asked for it, on the nominal and on perturbed plants.
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>
#include <string>

#include "aero2/controllers/fast_tracking_controller.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/tracking_limit.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::string read_default_config() {
  std::ifstream f(AERO2_SOURCE_DIR "/configs/sim.yaml");
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// The default configuration with the simulated plant's own model (the controllers keep the design model).
config::SystemConfig perturbed(double inertia_scale, double imbalance) {
  std::string text = read_default_config();
  const std::string anchor = "plant:\n";
  const auto at = text.find(anchor);
  REQUIRE(at != std::string::npos);
  char model[256];
  // J_p divides gravity, damping and input gain alike: a beam heavier by s has all three scaled by 1/s.
  std::snprintf(model, sizeof model, "  model: {gravity: %.10g, damping: %.10g, input_gain: %.10g}\n",
                0.8185 / inertia_scale, 0.0503 / inertia_scale, 0.0682 / inertia_scale);
  text.insert(at + anchor.size(), model);
  const std::string imb = "  imbalance: 0 ";
  const auto i = text.find(imb);
  REQUIRE(i != std::string::npos);
  text.replace(i, imb.size(), "  imbalance: " + std::to_string(imbalance) + " ");
  return config::load_system_config_string(text, AERO2_SOURCE_DIR "/configs/sim.yaml");
}

struct Summary {
  double profile = 0.0;
  double mean_mp = 0.0;
  double mean_tr = 0.0;
  double worst_e = 0.0;
  double worst_u_std = 0.0;
  bool faulted = false;
};

Summary evaluate_fast(const config::SystemConfig& config) {
  const auto results = eval::evaluate(config, {"fast"});
  REQUIRE(results.size() == 1);
  const auto& ev = results.front();
  Summary s;
  s.faulted = ev.faulted;
  s.profile = ev.profile_mean_abs_error_deg;
  for (const auto& m : ev.step_metrics) {
    s.mean_mp += m.overshoot_pct / 8.0;
    s.mean_tr += m.rise_time_s / 8.0;
    s.worst_e = std::max(s.worst_e, std::abs(m.steady_state_error));
    s.worst_u_std = std::max(s.worst_u_std, m.steady_voltage_std);
  }
  return s;
}

}  // namespace

TEST_CASE("fast tracks within 10 % of the physical limit on the default plant", "[fast][closed_loop]") {
  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto limit =
      eval::tracking_limit(config.sim.plant, config.loop.voltage_limit, rt::ReferenceProfile::paper_80s());
  double rise_bound = 0.0;
  for (const double deg : rt::paper_step_targets_deg()) {
    rise_bound += eval::time_optimal_transition(config.sim.plant, config.loop.voltage_limit, 0.0, deg * kDeg)
                      .rise_time_s /
                  8.0;
  }
  const Summary s = evaluate_fast(config);
  std::printf(
      "fast: 80-s %.3f deg (limit %.3f, x%.3f), Mp %.2f %%, t_r %.3f s (bound %.3f, x%.2f), "
      "worst |e| %.3f deg, u std %.2f V\n",
      s.profile, limit.mean_abs_error_rad / kDeg, s.profile / (limit.mean_abs_error_rad / kDeg), s.mean_mp,
      s.mean_tr, rise_bound, s.mean_tr / rise_bound, s.worst_e, s.worst_u_std);
  REQUIRE_FALSE(s.faulted);
  CHECK(s.profile <= 1.10 * limit.mean_abs_error_rad / kDeg);
  CHECK(s.mean_mp <= 5.0);
  CHECK(s.worst_e <= 0.1);
  CHECK(s.worst_u_std <= 1.5);
  CHECK(s.mean_tr <= 1.3 * rise_bound);
}

TEST_CASE("fast stays near the limit on heavier, lighter and unbalanced beams", "[fast][closed_loop]") {
  const auto nominal = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const double nominal_limit =
      eval::tracking_limit(nominal.sim.plant, nominal.loop.voltage_limit, rt::ReferenceProfile::paper_80s())
          .mean_abs_error_rad /
      kDeg;
  const struct {
    double inertia;
    double imbalance;
  } cases[] = {{1.2, 0.0}, {0.8, 0.0}, {1.0, 0.3}, {1.0, -0.3}};
  for (const auto& c : cases) {
    const auto config = perturbed(c.inertia, c.imbalance);
    const Summary s = evaluate_fast(config);
    std::printf(
        "fast, inertia x%.1f, imbalance %+.1f: 80-s %.3f deg (x%.3f of the nominal limit), "
        "worst |e| %.3f deg, Mp %.2f %%\n",
        c.inertia, c.imbalance, s.profile, s.profile / nominal_limit, s.worst_e, s.mean_mp);
    CHECK_FALSE(s.faulted);
    // Against the nominal plant's limit: a heavier beam's own limit is higher still (less acceleration).
    CHECK(s.profile <= 1.25 * nominal_limit);
    CHECK(s.worst_e <= 0.2);
  }
}

TEST_CASE("fast's configuration errors name the key", "[fast][config]") {
  std::string text = read_default_config();
  const auto at = text.find("    plan_voltage_fraction: 0.95");
  REQUIRE(at != std::string::npos);
  text.replace(at, std::string("    plan_voltage_fraction: 0.95").size(), "    plan_voltage_fraction: 1.5");
  try {
    (void)config::load_system_config_string(text, "bad.yaml");
    FAIL("accepted plan_voltage_fraction 1.5");
  } catch (const config::ConfigError& e) {
    CHECK_THAT(e.what(), Catch::Contains("bad.yaml:") && Catch::Contains("plan_voltage_fraction"));
  }
}
