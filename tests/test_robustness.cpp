// The robustness study (aero2-eval --robustness: plant_variants.cpp, robustness.cpp), plant.inertia_scale,
// and the physical limit beside every result (result_bounds.cpp in report.cpp).
#include <catch2/catch.hpp>
#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/eval/plant_variants.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/eval/result_bounds.hpp"
#include "aero2/eval/robustness.hpp"
#include "aero2/system/system_config.hpp"
#include "test_eval_harness.hpp"

using namespace aero2;

namespace {

std::string config_error(const std::string& yaml) {
  try {
    (void)config::load_system_config_string(yaml, "test.yaml");
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

eval::ControllerEvaluation evaluation(const std::string& name, double profile, double rise, bool faulted) {
  eval::ControllerEvaluation ev;
  ev.controller = name;
  ev.profile_mean_abs_error_deg = profile;
  for (double target : rt::paper_step_targets_deg()) {
    eval::StepMetrics m;
    m.target = target;
    m.rise_time_s = rise;
    m.steady_state_error = 0.05;
    ev.step_metrics.push_back(m);
  }
  ev.faulted = faulted;
  if (faulted) ev.fault = "step_+40: pitch_limit: pitch 61.0 deg beyond the limit";
  return ev;
}

}  // namespace

TEST_CASE("plant.inertia_scale divides the plant's J-dependent coefficients, not the design model's",
          "[robustness][config]") {
  const auto c =
      config::load_system_config_string("plant:\n  inertia_scale: 1.25\n  imbalance: 0.1\n", "t.yaml");
  CHECK(c.sim.plant.model.gravity == Approx(0.8185 / 1.25));
  CHECK(c.sim.plant.model.damping == Approx(0.0503 / 1.25));
  CHECK(c.sim.plant.model.input_gain == Approx(0.0682 / 1.25));
  CHECK(c.sim.plant.imbalance == Approx(0.1));  // an acceleration as given
  CHECK(c.model.gravity == Approx(0.8185));     // the controllers' model is unchanged
  const std::string e = config_error("plant:\n  inertia_scale: 0\n");
  CHECK_THAT(e, Catch::Contains("test.yaml:2") && Catch::Contains("inertia_scale"));
  CHECK_THAT(config_error("plant:\n  inertia_scale: fast\n"), Catch::Contains("inertia_scale"));
}

TEST_CASE("The plant variants perturb the configured plant and only it", "[robustness]") {
  const auto nominal = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto heavy = eval::with_plant_variant(nominal, eval::plant_variant("inertia+20%"));
  CHECK(heavy.sim.plant.model.input_gain == Approx(0.0682 / 1.2));
  CHECK(heavy.model.input_gain == Approx(0.0682));
  CHECK(eval::with_plant_variant(nominal, eval::plant_variant("imbalance-0.3")).sim.plant.imbalance ==
        Approx(-0.3));
  CHECK(eval::with_plant_variant(nominal, eval::plant_variant("noise0.1")).sim.plant.noise_std_rad ==
        Approx(0.1 * M_PI / 180.0));
  CHECK(eval::with_plant_variant(nominal, eval::plant_variant("deadzone1V")).sim.plant.dead_zone_v == 1.0);
  CHECK(eval::robustness_variants().front().name == "nominal");
  CHECK(eval::robustness_variants().size() == 7);
  CHECK_THROWS_WITH(eval::plant_variant("heavy"), Catch::Contains("inertia+20%"));
  // A heavier beam is slower: its limit is higher than the nominal plant's.
  CHECK(eval::result_bounds(heavy).profile_mean_abs_error_deg >
        eval::result_bounds(nominal).profile_mean_abs_error_deg + 0.1);
}

TEST_CASE("The robustness table marks a controller that faults on a perturbed plant", "[robustness]") {
  eval::RobustnessReport r;
  r.nominal.valid = true;
  r.nominal.profile_mean_abs_error_deg = 2.0;
  r.nominal.step_rise_time_s.assign(8, 0.5);
  r.nominal.mean_step_rise_time_s = 0.5;
  eval::VariantResult v{eval::plant_variant("inertia+20%"), r.nominal, {}};
  v.bounds.profile_mean_abs_error_deg = 2.5;
  v.controllers = {evaluation("lqi", 3.0, 1.0, false), evaluation("ppo", 4.0, 1.0, true)};
  r.variants.push_back(v);
  const std::string md = eval::robustness_markdown(r);
  CHECK(md.find("| inertia+20% (J_p × 1.2) | lqi | 3.00° | 1.50× | 1.20× | 0.05° |") != std::string::npos);
  CHECK(md.find("**fault (step_+40: pitch_limit: pitch 61.0 deg beyond the limit)**") != std::string::npos);
  const std::string csv = eval::robustness_csv(r);
  CHECK(csv.find("\"inertia+20%\",\"ppo\",4,2,1.6,") != std::string::npos);
  const auto j = nlohmann::json::parse(eval::robustness_json(r));
  CHECK(j["plants"][0]["controllers"]["ppo"]["faulted"] == true);
  CHECK(j["plants"][0]["controllers"]["lqi"]["x_nominal_limit"].get<double>() == Approx(1.5));
}

TEST_CASE("table.md and summary.json give every result as a multiple of the limit", "[robustness][report]") {
  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto bounds = eval::result_bounds(config);
  REQUIRE(bounds.valid);
  CHECK(bounds.profile_mean_abs_error_deg == Approx(2.198).margin(0.005));
  REQUIRE(bounds.step_rise_time_s.size() == 8);
  CHECK(bounds.step_rise_time_s[0] == Approx(0.253).margin(0.005));  // +5°
  CHECK(bounds.step_rise_time_s[3] == Approx(0.695).margin(0.005));  // +40°
  const std::vector<eval::ControllerEvaluation> results{
      evaluation("lqi", 2.0 * bounds.profile_mean_abs_error_deg, 2.0 * bounds.step_rise_time_s[0], false)};
  const std::string t = eval::table_markdown(results, bounds);
  CHECK(t.find("| mean \\|Δ\\|, 80-s run | | **2.20°** | **4.40°** (2.00×) |") != std::string::npos);
  CHECK(t.find("| t_r | +5° | 0.25 s | 0.51 s (2.00×) |") != std::string::npos);
  const auto j = nlohmann::json::parse(eval::summary_json(results, config, bounds));
  CHECK(j["limit"]["profile_mean_abs_error_deg"].get<double>() == Approx(bounds.profile_mean_abs_error_deg));
  CHECK(j["controllers"]["lqi"]["profile"]["limit_ratio"].get<double>() == Approx(2.0));
  CHECK(j["controllers"]["lqi"]["steps"][0]["rise_time_limit_ratio"].get<double>() == Approx(2.0));
  // A voltage clamp too low to hold 40°: no limit, said so, and no ratio.
  auto weak = config;
  weak.loop.voltage_limit = 5.0;
  const auto none = eval::result_bounds(weak);
  CHECK_FALSE(none.valid);
  CHECK(eval::table_markdown(results, none).find("limit: not available (") != std::string::npos);
}

TEST_CASE("aero2-eval --robustness reports every plant for a controller in one table", "[robustness]") {
  test::EvalScratch s("robust");
  const auto r = s.run(
      "build/bin/aero2-eval --config configs/sim.yaml --controller lqi --robustness --runs-in thread --quiet "
      "--out out");
  INFO(r.out);
  REQUIRE(r.status == 0);
  for (const auto& v : eval::robustness_variants())
    CHECK(r.out.find("| " + v.name + " (" + v.description + ") | lqi |") != std::string::npos);
  const auto j = nlohmann::json::parse(test::read_text(s.dir() / "out/robustness.json"));
  CHECK(j["plants"].size() == 7);
  CHECK(test::read_text(s.dir() / "out/robustness.csv").find("\"deadzone1V\",\"lqi\",") != std::string::npos);
}
