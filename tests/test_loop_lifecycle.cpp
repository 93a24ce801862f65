// rt::LoopLifecycle, the one owner of a loop's life (issue 26 item 2): transitions in order, refused out of
// order with a clear error and nothing done, and every failing transition ending in the safe state (0 V,
// amplifiers off). The programs' paths through it (aero2-eval's run_protocol_segment) keep their results.
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "aero2/eval/evaluation.hpp"
#include "aero2/hal/sim_backend.hpp"
#include "aero2/rt/loop_lifecycle.hpp"
#include "aero2/rt/realtime_reference.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// A simulated plant that logs every lifecycle call the owner makes, and fails a transition on request.
class LoggingBackend final : public hal::Backend {
 public:
  LoggingBackend() : sim_(hal::SimBackendParams{}) {}
  std::string_view name() const noexcept override { return "logging"; }
  bool physical() const noexcept override { return false; }
  void configure() override {
    log.emplace_back("configure");
    if (fail_configure) throw hal::Error("no device (test)");
    sim_.configure();
  }
  void activate() override {
    log.emplace_back("activate");
    if (fail_activate) throw hal::Error("the amplifiers did not enable (test)");
    sim_.activate();
    amplifiers = true;
  }
  hal::IoStatus read(double now_s, hal::Measurement& out) noexcept override { return sim_.read(now_s, out); }
  hal::IoStatus write(const hal::Command& command) noexcept override {
    last_voltage = command.voltage;
    ++writes;
    return sim_.write(command);
  }
  void deactivate() noexcept override {
    log.emplace_back("deactivate");
    sim_.deactivate();
    amplifiers = false;
  }
  void cleanup() noexcept override {
    log.emplace_back("cleanup");
    sim_.cleanup();
  }
  const hal::Fault& fault() const noexcept override { return sim_.fault(); }
  int pitch_counts_per_rev() const noexcept override { return sim_.pitch_counts_per_rev(); }

  std::vector<std::string> log;  // configure / activate / deactivate / cleanup, in order
  bool fail_configure = false;
  bool fail_activate = false;
  bool amplifiers = false;
  double last_voltage = NAN;
  int writes = 0;

 private:
  hal::SimBackend sim_;
};

// A controller that drives a constant voltage (or NaN: a controller fault), counting its prepare() calls.
class ConstantController final : public ctl::Controller {
 public:
  explicit ConstantController(double voltage, double period = 0.002) : voltage_(voltage), period_(period) {}
  std::string_view name() const noexcept override { return "constant"; }
  double period_s() const noexcept override { return period_; }
  void prepare(ctl::ExecutionMode mode) override {
    ++prepares;
    prepared_mode = mode;
    if (fail_prepare) throw std::runtime_error("the solver did not start (test)");
  }
  void reset(const ctl::ControlInput& /*input*/) noexcept override {}
  ctl::ControlOutput update(const ctl::ControlInput& /*input*/) noexcept override { return {voltage_}; }

  int prepares = 0;
  ctl::ExecutionMode prepared_mode = ctl::ExecutionMode::real_time;
  bool fail_prepare = false;

 private:
  double voltage_;
  double period_;
};

using Log = std::vector<std::string>;

rt::RealtimeParams test_params() {
  rt::RealtimeParams p;
  p.priority = 0;  // SCHED_OTHER: no privilege needed, reported as degraded
  p.lock_memory = false;
  p.hold_dma_latency = false;
  return p;
}

}  // namespace

TEST_CASE("LoopLifecycle runs configure, activate, run, cleanup in order and prepares once", "[lifecycle]") {
  LoggingBackend backend;
  ConstantController c(1.5);
  ctl::Controller* slots[] = {&c};
  rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
  CHECK(lifecycle.state() == rt::LifecycleState::unconfigured);
  CHECK(backend.log.empty());  // nothing is touched before configure()

  lifecycle.configure();
  CHECK(lifecycle.state() == rt::LifecycleState::inactive);
  CHECK(c.prepares == 1);
  CHECK(c.prepared_mode == ctl::ExecutionMode::virtual_clock);
  lifecycle.activate();
  CHECK(lifecycle.state() == rt::LifecycleState::active);
  const auto result = lifecycle.run_virtual(rt::ReferenceProfile::constant(0.0, 0.1));
  CHECK_FALSE(result.faulted);
  CHECK(result.samples.size() == 51);  // ticks 0 .. 0.1 s / 2 ms
  CHECK(result.samples.back().voltage == Approx(1.5));
  CHECK(lifecycle.state() == rt::LifecycleState::active);
  lifecycle.deactivate();
  CHECK(lifecycle.state() == rt::LifecycleState::inactive);
  CHECK(backend.last_voltage == 0.0);
  CHECK_FALSE(backend.amplifiers);

  // Configuring again (a reset) builds a new loop but does not prepare the controllers a second time.
  lifecycle.configure();
  CHECK(c.prepares == 1);
  lifecycle.cleanup();
  CHECK(lifecycle.state() == rt::LifecycleState::unconfigured);
  CHECK(backend.log == Log{"configure", "activate", "deactivate", "configure", "deactivate", "cleanup"});
}

TEST_CASE("LoopLifecycle refuses a transition out of order with a clear error and does nothing",
          "[lifecycle]") {
  LoggingBackend backend;
  ConstantController c(1.0);
  ctl::Controller* slots[] = {&c};
  rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
  const auto profile = rt::ReferenceProfile::constant(0.0, 0.01);

  CHECK_THROWS_MATCHES(lifecycle.run_virtual(profile), rt::LifecycleError,
                       Catch::Message("loop lifecycle: run (needs active: configure and activate first) "
                                      "refused in state unconfigured"));
  CHECK_THROWS_AS(lifecycle.activate(), rt::LifecycleError);
  CHECK_THROWS_AS(lifecycle.loop(), rt::LifecycleError);
  CHECK_THROWS_AS(lifecycle.runner(), rt::LifecycleError);
  CHECK_THROWS_AS(lifecycle.request_arm(true), rt::LifecycleError);
  CHECK(backend.log.empty());
  CHECK(c.prepares == 0);

  lifecycle.configure();
  // Run before activate: the amplifiers are off, nothing may move.
  CHECK_THROWS_WITH(lifecycle.run_virtual(profile),
                    Catch::Contains("run (needs active") && Catch::Contains("refused in state inactive"));
  CHECK_THROWS_WITH(lifecycle.request_arm(true), Catch::Contains("the amplifiers are off"));
  lifecycle.request_arm(false);  // disarming is always allowed
  rt::ReferencePlayer reference({profile}, 0.002);
  CHECK_THROWS_WITH(lifecycle.start_realtime(reference, test_params(), {}, 10, nullptr, /*arm=*/true),
                    Catch::Contains("arm at the run's start"));
  CHECK_FALSE(lifecycle.has_runner());
  CHECK(lifecycle.state() == rt::LifecycleState::inactive);
  CHECK(backend.log == Log{"configure"});

  lifecycle.activate();
  CHECK_THROWS_WITH(lifecycle.activate(), Catch::Contains("refused in state active"));
  CHECK_THROWS_WITH(lifecycle.configure(), Catch::Contains("deactivate an active backend first"));
  CHECK(backend.log == Log{"configure", "activate"});
  CHECK(backend.amplifiers);
}

TEST_CASE("LoopLifecycle: a backend whose activate throws ends in the safe state", "[lifecycle]") {
  LoggingBackend backend;
  backend.fail_activate = true;
  ConstantController c(3.0);
  ctl::Controller* slots[] = {&c};
  {
    rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
    lifecycle.configure();
    const int writes = backend.writes;
    CHECK_THROWS_MATCHES(lifecycle.activate(), hal::Error,
                         Catch::Message("the amplifiers did not enable (test)"));
    // 0 V written, the amplifiers off, and nothing runs.
    CHECK(backend.writes == writes + 1);
    CHECK(backend.last_voltage == 0.0);
    CHECK_FALSE(backend.amplifiers);
    CHECK(backend.log == Log{"configure", "activate", "deactivate"});
    CHECK(lifecycle.state() == rt::LifecycleState::inactive);
    CHECK_THROWS_AS(lifecycle.run_virtual(rt::ReferenceProfile::constant(0.0, 0.01)), rt::LifecycleError);
  }
  // The owner is the guard: leaving its scope released the device.
  CHECK(backend.log.back() == "cleanup");
}

TEST_CASE("LoopLifecycle: a controller whose prepare throws ends in the safe state", "[lifecycle]") {
  LoggingBackend backend;
  ConstantController good(1.0);
  ConstantController bad(2.0);
  bad.fail_prepare = true;
  ctl::Controller* slots[] = {&good, &bad};
  {
    rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::real_time);
    CHECK_THROWS_MATCHES(lifecycle.configure(), std::runtime_error,
                         Catch::Message("the solver did not start (test)"));
    CHECK(backend.last_voltage == 0.0);
    CHECK_FALSE(backend.amplifiers);
    CHECK(backend.log == Log{"configure", "deactivate"});
    CHECK(lifecycle.state() == rt::LifecycleState::unconfigured);
    CHECK_FALSE(lifecycle.has_loop());
    CHECK_THROWS_AS(lifecycle.activate(), rt::LifecycleError);
  }
  CHECK(backend.log == Log{"configure", "deactivate", "deactivate", "cleanup"});
}

TEST_CASE("LoopLifecycle: a failed configure or loop check ends in the safe state", "[lifecycle]") {
  SECTION("the backend's configure throws: nothing was configured, no 0 V is written to it") {
    LoggingBackend backend;
    backend.fail_configure = true;
    ConstantController c(1.0);
    ctl::Controller* slots[] = {&c};
    rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
    CHECK_THROWS_AS(lifecycle.configure(), hal::Error);
    CHECK(backend.log == Log{"configure", "deactivate"});
    CHECK(backend.writes == 0);
    CHECK(c.prepares == 0);  // the device first: a controller's threads do not start for a missing bench
    CHECK(lifecycle.state() == rt::LifecycleState::unconfigured);
  }
  SECTION("a controller period off the base grid: the loop's check, after the safe state") {
    LoggingBackend backend;
    ConstantController c(1.0, 0.003);
    ctl::Controller* slots[] = {&c};
    rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
    CHECK_THROWS_WITH(lifecycle.configure(), Catch::Contains("is not a whole multiple of the base period"));
    CHECK(backend.last_voltage == 0.0);
    CHECK(backend.log == Log{"configure", "deactivate"});
    CHECK_THROWS_AS(rt::controller_period_ticks(rt::LoopConfig{}, c), std::invalid_argument);
  }
}

TEST_CASE("LoopLifecycle: a fault in a tick leaves it faulted until configured again", "[lifecycle]") {
  LoggingBackend backend;
  ConstantController c(NAN);  // a non-finite output: the loop's controller fault
  ctl::Controller* slots[] = {&c};
  rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::virtual_clock);
  lifecycle.configure();
  lifecycle.activate();
  const auto result = lifecycle.run_virtual(rt::ReferenceProfile::constant(0.0, 0.1));
  REQUIRE(result.faulted);
  CHECK(result.fault.code == hal::FaultCode::controller_error);
  CHECK(lifecycle.state() == rt::LifecycleState::faulted);
  CHECK(backend.last_voltage == 0.0);
  CHECK_FALSE(backend.amplifiers);
  CHECK_THROWS_WITH(lifecycle.activate(), Catch::Contains("refused in state faulted"));
  CHECK_THROWS_AS(lifecycle.run_virtual(rt::ReferenceProfile::constant(0.0, 0.1)), rt::LifecycleError);
  lifecycle.configure();  // a reset: a new loop, disarmed
  CHECK(lifecycle.state() == rt::LifecycleState::inactive);
  CHECK(lifecycle.loop().state() == rt::LoopState::disarmed);
}

TEST_CASE("LoopLifecycle runs the real clock: disarmed while inactive, stop tick at 0 V, faults latched",
          "[lifecycle][realtime]") {
  LoggingBackend backend;
  ConstantController c(2.0);
  ctl::Controller* slots[] = {&c};
  rt::ReferencePlayer reference({rt::ReferenceProfile::constant(5 * kDeg, 1.0)}, 0.002);
  rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::real_time);
  lifecycle.configure();

  // Inactive (a physical bench before its first arm): the loop runs disarmed, 0 V, amplifiers off.
  (void)lifecycle.start_realtime(reference, test_params(), {}, 49);
  CHECK(lifecycle.state() == rt::LifecycleState::running);
  CHECK_THROWS_WITH(lifecycle.activate(), Catch::Contains("refused in state running"));
  CHECK_THROWS_WITH(lifecycle.cleanup(), Catch::Contains("a real-clock run owns the backend"));
  CHECK_THROWS_WITH(lifecycle.request_arm(true), Catch::Contains("the amplifiers are off"));
  CHECK(lifecycle.join_realtime() == rt::RunnerExit::duration);
  CHECK(lifecycle.state() == rt::LifecycleState::inactive);
  CHECK(lifecycle.runner().latest().sample.state == rt::LoopState::disarmed);
  CHECK(backend.last_voltage == 0.0);

  // Active and armed at the first tick; the operator's stop ends in the stop tick's 0 V.
  lifecycle.activate();
  (void)lifecycle.start_realtime(reference, test_params(), {}, rt::RealtimeRunner::kNoStopTick, nullptr,
                                 true);
  while (lifecycle.runner().heartbeat() < 20) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  CHECK(lifecycle.runner().latest().sample.voltage == Approx(2.0));
  CHECK(lifecycle.stop_realtime() == rt::RunnerExit::stopped);
  CHECK(lifecycle.state() == rt::LifecycleState::active);
  CHECK(backend.last_voltage == 0.0);
  CHECK(backend.amplifiers);  // a stop commands 0 V; deactivate() switches the amplifiers off
  CHECK(lifecycle.stop_realtime() == rt::RunnerExit::stopped);  // no run going: how the last one ended

  // A fault on the loop thread: 0 V and amplifiers off in its tick, and the lifecycle faulted.
  (void)lifecycle.start_realtime(reference, test_params(), {}, rt::RealtimeRunner::kNoStopTick, nullptr,
                                 true);
  lifecycle.loop().request_fault(hal::FaultCode::requested);
  CHECK(lifecycle.join_realtime() == rt::RunnerExit::faulted);
  CHECK(lifecycle.state() == rt::LifecycleState::faulted);
  CHECK(backend.last_voltage == 0.0);
  CHECK_FALSE(backend.amplifiers);
  CHECK(backend.log == Log{"configure", "activate", "deactivate"});
}

TEST_CASE("LoopLifecycle's destructor ends a real-clock run and releases the device",
          "[lifecycle][realtime]") {
  LoggingBackend backend;
  ConstantController c(2.0);
  ctl::Controller* slots[] = {&c};
  rt::ReferencePlayer reference({rt::ReferenceProfile::constant(0.0, 1.0)}, 0.002);
  {
    rt::LoopLifecycle lifecycle(rt::LoopConfig{}, backend, slots, 0, ctl::ExecutionMode::real_time);
    lifecycle.configure();
    lifecycle.activate();
    (void)lifecycle.start_realtime(reference, test_params(), {}, rt::RealtimeRunner::kNoStopTick, nullptr,
                                   true);
    while (lifecycle.runner().heartbeat() < 5) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  CHECK(backend.last_voltage == 0.0);
  CHECK_FALSE(backend.amplifiers);
  CHECK(backend.log == Log{"configure", "activate", "deactivate", "cleanup"});
}

TEST_CASE("run_protocol_segment through the lifecycle gives the samples of the loop driven by hand",
          "[lifecycle][eval]") {
  // The sequence every program wrote itself before (issue 26): prepare, loop, configure, activate, run,
  // deactivate, cleanup. The owner's order (configure, prepare, loop) must not change a single sample.
  const auto config = config::load_system_config(std::string(AERO2_SOURCE_DIR) + "/configs/sim.yaml");
  const auto profile = rt::ReferenceProfile::step(20 * kDeg, 1.0, 3.0);
  const auto through_owner = eval::run_protocol_segment(config, "lqi", profile);

  auto controller = config::make_controller(config, "lqi");
  controller->prepare(ctl::ExecutionMode::virtual_clock);
  auto backend = config::make_sim_backend(config);
  ctl::Controller* slots[] = {controller.get()};
  rt::ControlLoop loop(config.loop, *backend, slots, 0);
  backend->configure();
  backend->activate();
  const auto by_hand = rt::run_virtual(loop, profile);
  backend->deactivate();
  backend->cleanup();

  REQUIRE(through_owner.samples.size() == by_hand.samples.size());
  CHECK(through_owner.samples.size() == 2001);
  for (std::size_t i = 0; i < by_hand.samples.size(); ++i) {
    REQUIRE(through_owner.samples[i].pitch_rad == by_hand.samples[i].pitch_rad);
    REQUIRE(through_owner.samples[i].voltage == by_hand.samples[i].voltage);
  }
  CHECK(through_owner.faulted == by_hand.faulted);
  // It moved: 20° reached within 3 s.
  CHECK(std::abs(by_hand.samples.back().pitch_rad - 20 * kDeg) < 2 * kDeg);
}
