// The controller registry and the one controller-set builder aero2-eval and aero2d share
// (config/include/aero2/system/controller_registry.hpp, docs/controllers.md). The worked example of
// "Adding a controller" (examples/pid_controller.hpp) is registered here with its one line and run on the
// simulated plant through aero2-eval's path.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "../examples/pid_controller.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Registered for one test case: the suite may run every case in one process.
struct ExampleRegistration {
  ExampleRegistration() {
    // The registration line of docs/controllers.md, "Adding a controller".
    config::register_controller(
        {"pid",
         "PID with gravity feed-forward, poles placed on the model (examples/pid_controller.hpp)",
         [](const config::SystemConfig& c) -> std::unique_ptr<ctl::Controller> {
           return std::make_unique<examples::PidController>(
               examples::PidParams{c.model, c.loop.voltage_limit});
         },
         {},       // configured: always (it needs only model: and loop:)
         {},       // solver_serialised: never (no process-wide solver)
         false});  // costly: no optimisation per update
  }
  ~ExampleRegistration() { config::unregister_controller("pid"); }
  ExampleRegistration(const ExampleRegistration&) = delete;
  ExampleRegistration& operator=(const ExampleRegistration&) = delete;
};

}  // namespace

TEST_CASE("a controller added with one registration line is configured, selectable and runs in the loop",
          "[controllers][registry]") {
  const ExampleRegistration pid;
  const auto names = config::controller_names();
  REQUIRE(names.size() >= 5);
  CHECK(std::vector<std::string>(names.begin(), names.begin() + 4) ==
        std::vector<std::string>{"lqi", "mpc", "ppo", "fast"});
  CHECK(names.back() == "pid");

  // The configuration accepts it by name (`controller:` is checked against the registry).
  const auto chosen = config::load_system_config_string("controller: pid\n", "pid.yaml");
  CHECK(chosen.controller == "pid");

  const auto config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  CHECK(config::controller_configured(config, "pid"));
  CHECK_FALSE(config::controller_solver_serialised(config, "pid"));
  // MPC is serialised only when its Ipopt uses MUMPS (not thread-safe); the default dense solver is
  // reentrant.
  CHECK_FALSE(config::controller_solver_serialised(config, "mpc"));
  auto with_mumps = config;
  with_mumps.mpc.kkt_solver = ctl::KktSolver::mumps;
  CHECK(config::controller_solver_serialised(with_mumps, "mpc"));

  // aero2d's set: every configured controller, the example among them.
  const auto set = config::build_controller_set(config, {"all", config.controller, true},
                                                ctl::ExecutionMode::virtual_clock);
  REQUIRE(set.slot_of("pid"));
  CHECK(set.slots[*set.slot_of("pid")]->name() == "pid");
  // Only what sim.yaml does not configure is left out: the external controller (no controllers.external).
  REQUIRE(set.left_out.size() == 1);
  CHECK(set.left_out[0].name == "external");
  CHECK_FALSE(set.left_out[0].failed);

  // aero2-eval's path: the paper's step tests on a fresh simulated plant with a fresh controller. The
  // triple pole at −1.5 rad/s settles in ~5 s; 60 s after the step the integrator has removed the error
  // down to the encoder's resolution (0.18°).
  for (const double target : {10.0, -20.0, 40.0}) {
    INFO("step to " << target << " deg");
    const auto run = eval::run_protocol_segment(config, "pid", rt::ReferenceProfile::step(target * kDeg));
    REQUIRE_FALSE(run.faulted);
    REQUIRE(run.samples.size() > 30000);
    const auto& last = run.samples.back();
    CHECK(std::abs(last.pitch_rad / kDeg - target) <= 0.2);
    double peak = 0.0;
    for (const auto& s : run.samples) peak = std::max(peak, std::abs(s.pitch_rad / kDeg));
    CHECK(peak <= std::abs(target) * 1.3);  // bounded overshoot: the anti-windup holds with 40° (saturated)
  }
}

TEST_CASE("the controller-set builder: 'all' leaves unconfigured controllers out, a named one must build",
          "[controllers][registry]") {
  // No controllers.ppo section: ppo is registered but not configured.
  const auto config = config::load_system_config_string("controller: lqi\n", "no-ppo.yaml");
  const auto all = config::build_controller_set(config, config::ControllerChoice::named("all"),
                                                ctl::ExecutionMode::virtual_clock);
  CHECK(all.names == std::vector<std::string>{"lqi", "mpc", "fast"});
  // ppo (no policy) and external (no socket) are registered but not configured.
  REQUIRE(all.left_out.size() == 2);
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
  CHECK_THROWS_WITH(config::build_controller_set(config, config::ControllerChoice::named("pd"),
                                                 ctl::ExecutionMode::virtual_clock),
                    Catch::Contains("unknown controller 'pd' (registered: lqi, mpc, ppo, fast, external)"));

  CHECK_THROWS_AS(config::register_controller(
                      {"lqi",
                       "again",
                       [](const config::SystemConfig&) { return std::unique_ptr<ctl::Controller>(); },
                       {},
                       {},
                       false}),
                  std::invalid_argument);
  CHECK_FALSE(config::unregister_controller("lqi"));  // built-in controllers stay
  CHECK(config::controller_names().size() == 5);
}
