// The controller registry and the one controller-set builder aero2-eval and aero2d share
// (system/include/aero2/system/controller_registry.hpp, docs/controllers.md). A plug-in registered at run
// time (register_controller, as aero2-eval --policy and the RT-contract test do) owns its section like a
// built-in one and runs on the simulated plant through aero2-eval's path. The worked example
// (controllers/pid) carries its own test (controllers/pid/test_pid.cpp).
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/controllers/mpc_params.hpp"
#include "aero2/controllers/plugin.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A second LQI with a section of its own (controllers.lqi_slow, its period 10 ms by default), registered for
// one test case: the suite may run every case in one process.
struct RuntimeRegistration {
  RuntimeRegistration() {
    ctl::ControllerPlugin p;
    p.name = "lqi_slow";
    p.description = "LQI at 10 ms (tests/test_controller_registry.cpp)";
    p.schema = {{"period_ms", "number", "10", "update period"}};
    p.parse = ctl::parser<ctl::LqiParams>(
        [](const config::ConfigNode& section, const ctl::LoopFacts& facts, const ctl::ControllerSections&) {
          auto lqi = ctl::parse_lqi(section, facts);
          lqi.period_s = section.number_in("period_ms", 10.0, 0.1, 1000.0) * 1e-3;
          return lqi;
        });
    p.make = ctl::factory<ctl::LqiParams>([](const ctl::LqiParams& s, const ctl::LoopFacts&) {
      return std::unique_ptr<ctl::Controller>(std::make_unique<ctl::LqiController>(s));
    });
    p.period_s = ctl::query<ctl::LqiParams>([](const ctl::LqiParams& s) { return s.period_s; });
    config::register_controller(std::move(p));
  }
  ~RuntimeRegistration() { config::unregister_controller("lqi_slow"); }
  RuntimeRegistration(const RuntimeRegistration&) = delete;
  RuntimeRegistration& operator=(const RuntimeRegistration&) = delete;
};

// The registered names that configs/sim.yaml leaves unconfigured, in registry order.
std::vector<std::string> unconfigured_in(const config::SystemConfig& config) {
  std::vector<std::string> names;
  for (const auto& p : config::registered_controllers()) {
    if (!p.experiment && !config::controller_configured(config, p.name)) names.push_back(p.name);
  }
  return names;
}

}  // namespace

TEST_CASE("a controller registered at run time owns its section, is selectable and runs in the loop",
          "[controllers][registry]") {
  const RuntimeRegistration slow;
  const auto names = config::controller_names();
  REQUIRE(names.size() >= 5);
  CHECK(std::vector<std::string>(names.begin(), names.begin() + 4) ==
        std::vector<std::string>{"lqi", "mpc", "ppo", "fast"});
  CHECK(names.back() == "lqi_slow");

  // The configuration accepts it by name (`controller:` is checked against the registry) and its section's
  // keys (strict: anything else is refused, with file, line and key).
  const auto chosen = config::load_system_config_string(
      "controller: lqi_slow\ncontrollers:\n  lqi_slow:\n    period_ms: 20\n", "slow.yaml");
  CHECK(chosen.controller == "lqi_slow");
  CHECK(chosen.section<ctl::LqiParams>("lqi_slow").period_s == Approx(0.02));
  CHECK_THROWS_WITH(
      config::load_system_config_string("controllers:\n  lqi_slow:\n    period_msec: 20\n", "slow.yaml"),
      "slow.yaml:3:5: controllers.lqi_slow.period_msec: unknown key");
  // Its period is checked against the base tick like every controller's.
  CHECK_THROWS_WITH(
      config::load_system_config_string("controllers:\n  lqi_slow:\n    period_ms: 3\n", "slow.yaml"),
      Catch::Contains("controllers.lqi_slow.period_ms: period 3 ms is not a whole multiple"));

  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  CHECK(config::controller_configured(config, "lqi_slow"));
  CHECK_FALSE(config::controller_solver_serialised(config, "lqi_slow"));
  // MPC is serialised only when its Ipopt uses MUMPS (not thread-safe); the default dense solver is
  // reentrant.
  CHECK_FALSE(config::controller_solver_serialised(config, "mpc"));
  auto with_mumps = config;
  with_mumps.edit_section<ctl::MpcParams>("mpc",
                                          [](ctl::MpcParams& p) { p.kkt_solver = ctl::KktSolver::mumps; });
  CHECK(config::controller_solver_serialised(with_mumps, "mpc"));

  // aero2d's set: every configured controller, the new one among them.
  const auto set = config::build_controller_set(config, {"all", config.controller, true},
                                                ctl::ExecutionMode::virtual_clock);
  REQUIRE(set.slot_of("lqi_slow"));
  CHECK(set.slots[*set.slot_of("lqi_slow")]->period_s() == Approx(0.01));
  // Only what sim.yaml does not configure is left out: the external controller (no controllers.external),
  // and an example controller that needs its own section (controllers/pid, when built).
  const auto unconfigured = unconfigured_in(config);
  REQUIRE(!unconfigured.empty());
  CHECK(unconfigured[0] == "external");
  REQUIRE(set.left_out.size() == unconfigured.size());
  CHECK(set.left_out[0].name == "external");
  CHECK_FALSE(set.left_out[0].failed);

  // aero2-eval's path: the paper's step tests on a fresh simulated plant with a fresh controller.
  for (const double target : {10.0, -20.0}) {
    INFO("step to " << target << " deg");
    const auto run =
        eval::run_protocol_segment(config, "lqi_slow", rt::ReferenceProfile::step(target * kDeg));
    REQUIRE_FALSE(run.faulted);
    REQUIRE(run.samples.size() > 30000);
    CHECK(std::abs(run.samples.back().pitch_rad / kDeg - target) <= 0.2);
  }
}

TEST_CASE("the controller-set builder: 'all' leaves unconfigured controllers out, a named one must build",
          "[controllers][registry]") {
  // No controllers.ppo section: ppo is registered but not configured.
  const auto config = config::load_system_config_string("controller: lqi\n", "no-ppo.yaml");
  const auto all = config::build_controller_set(config, config::ControllerChoice::named("all"),
                                                ctl::ExecutionMode::virtual_clock);
  CHECK(all.names == std::vector<std::string>{"lqi", "mpc", "fast"});
  // ppo (no policy) and external (no socket) are registered but not configured (and the example controller
  // without its section, when built).
  REQUIRE(all.left_out.size() >= 2);
  CHECK(all.left_out[0].name == "ppo");
  CHECK(all.left_out[0].reason == "not configured");
  CHECK_FALSE(all.left_out[0].failed);
  CHECK(all.left_out[1].name == "external");
  CHECK(all.slots.size() == all.names.size());
  CHECK(all.slots[1]->name() == "mpc");

  const auto one = config::build_controller_set(config, config::ControllerChoice::named("fast"),
                                                ctl::ExecutionMode::virtual_clock);
  CHECK(one.names == std::vector<std::string>{"fast"});

  CHECK_THROWS_WITH(config::build_controller_set(config, config::ControllerChoice::named("ppo"),
                                                 ctl::ExecutionMode::virtual_clock),
                    Catch::Contains("no-ppo.yaml: controllers.ppo: not configured"));
  CHECK_THROWS_WITH(
      config::build_controller_set(config, {"all", "ppo", true}, ctl::ExecutionMode::virtual_clock),
      Catch::Contains("not configured"));
  CHECK_THROWS_WITH(
      config::build_controller_set(config, config::ControllerChoice::named("pd"),
                                   ctl::ExecutionMode::virtual_clock),
      Catch::Contains("unknown controller 'pd' (registered: lqi, mpc, ppo, fast, preview, external"));

  const auto before = config::controller_names();
  ctl::ControllerPlugin again;
  again.name = "lqi";
  again.make = [](const ctl::ControllerSettings*, const ctl::LoopFacts&) {
    return std::unique_ptr<ctl::Controller>();
  };
  CHECK_THROWS_AS(config::register_controller(again), std::invalid_argument);
  CHECK_FALSE(config::unregister_controller("lqi"));  // built-in controllers stay
  CHECK(config::controller_names() == before);
}
