// The loop core: safety clamp, soft pitch limit, controller decimation and zero-order hold, bumpless
// switching, faults ending in the safe state within the tick.
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <numbers>
#include <thread>

#include "aero2/base/spsc_queue.hpp"
#include "aero2/hal/sim_backend.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/virtual_run.hpp"

using namespace aero2;

namespace {

// A controller that outputs a scripted voltage and counts its calls.
class ScriptedController final : public ctl::Controller {
 public:
  ScriptedController(double period, double voltage) : period_(period), voltage_(voltage) {}
  std::string_view name() const noexcept override { return "scripted"; }
  double period_s() const noexcept override { return period_; }
  void reset(const ctl::ControlInput& in) noexcept override {
    ++resets;
    reset_voltage = in.applied_voltage;
  }
  ctl::ControlOutput update(const ctl::ControlInput& in) noexcept override {
    ++updates;
    last_time = in.time_s;
    return {voltage_ + static_cast<double>(updates) * step, status};
  }
  double period_;
  double voltage_;
  double step = 0.0;
  int updates = 0;
  int resets = 0;
  double reset_voltage = NAN;
  double last_time = NAN;
  ctl::UpdateStatus status = ctl::UpdateStatus::ok;
};

hal::SimBackendParams sim_params() {
  return hal::SimBackendParams{};
}

}  // namespace

TEST_CASE("controllers run at their own period with a zero-order hold in between", "[loop]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController c(0.020, 1.0);
  c.step = 0.5;
  ctl::Controller* slots[] = {&c};
  rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
  loop.request_arm(true);
  std::vector<double> volts;
  for (std::uint64_t k = 0; k < 50; ++k) {
    loop.tick(k, 0.0);
    volts.push_back(loop.last().voltage);
    CHECK(loop.last().controller_ran == (k % 10 == 0));
  }
  CHECK(c.updates == 5);
  CHECK(volts[0] == Approx(1.5));
  CHECK(volts[9] == Approx(1.5));
  CHECK(volts[10] == Approx(2.0));
  CHECK(c.last_time == Approx(0.08));
}

TEST_CASE("a slow controller whose due tick was skipped by an overrun runs at the next tick", "[loop]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController c(0.020, 1.0);
  ctl::Controller* slots[] = {&c};
  rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
  loop.request_arm(true);
  // The real-time runner skips ticks 9..11 (an overrun): tick 10, the due one, never happens.
  std::vector<std::uint64_t> ran;
  for (std::uint64_t k = 0; k < 31; ++k) {
    if (k >= 9 && k <= 11) continue;
    loop.tick(k, 0.0);
    if (loop.last().controller_ran) ran.push_back(k);
  }
  // Late at 12, then back on the original grid (20, 30), not shifted to 22, 32.
  CHECK(ran == std::vector<std::uint64_t>{0, 12, 20, 30});
}

TEST_CASE("the safety layer clamps the voltage to the configured limit", "[loop]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController c(0.002, 50.0);
  ctl::Controller* slots[] = {&c};
  rt::LoopConfig cfg;
  cfg.voltage_limit = 18.0;
  cfg.safety.enabled = false;  // the clamp alone (the filter's ±58° default needs more than 18 V: safety.md)
  rt::ControlLoop loop(cfg, backend, slots, 0);
  loop.request_arm(true);
  loop.tick(0, 0.0);
  CHECK(loop.last().voltage == 18.0);
  CHECK(loop.last().controller_voltage == 50.0);
}

TEST_CASE("pitch beyond the soft limit ends in 0 V and amplifiers off in the same tick", "[loop][safety]") {
  auto p = sim_params();
  p.initial.pitch_rad = 0.5;
  p.initial.rate_rad_s = 0.0;
  hal::SimBackend backend(p);
  backend.configure();
  backend.activate();
  ScriptedController c(0.002, 24.0);
  ctl::Controller* slots[] = {&c};
  rt::LoopConfig cfg;
  cfg.pitch_limit_rad = 0.6;
  rt::ControlLoop loop(cfg, backend, slots, 0);
  auto result = rt::run_virtual(loop, rt::ReferenceProfile::constant(0.0, 10.0));
  REQUIRE(result.faulted);
  CHECK(result.fault.code == hal::FaultCode::pitch_limit);
  CHECK(std::string(result.fault.message()).find("beyond the soft limit") != std::string::npos);
  CHECK(result.samples.back().voltage == 0.0);
  CHECK(result.samples.back().state == rt::LoopState::faulted);
  CHECK_FALSE(backend.amplifiers_enabled());
  // The previous tick was still within the limit: the trip happened on the first tick beyond it.
  const auto& before = result.samples[result.samples.size() - 2];
  CHECK(std::abs(before.pitch_rad) <= cfg.pitch_limit_rad);
}

TEST_CASE("a controller fault or a non-finite output is a loop fault", "[loop][safety]") {
  for (int variant = 0; variant < 2; ++variant) {
    hal::SimBackend backend(sim_params());
    backend.configure();
    backend.activate();
    ScriptedController c(0.002, variant == 0 ? 1.0 : std::numeric_limits<double>::quiet_NaN());
    if (variant == 0) c.status = ctl::UpdateStatus::fault;
    ctl::Controller* slots[] = {&c};
    rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
    loop.request_arm(true);
    CHECK(loop.tick(0, 0.0) == rt::LoopState::faulted);
    CHECK(loop.fault().code == hal::FaultCode::controller_error);
    CHECK(loop.last().voltage == 0.0);
    CHECK_FALSE(backend.amplifiers_enabled());
  }
}

TEST_CASE("fallback updates are counted and their voltage applied", "[loop]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController c(0.002, 2.0);
  c.status = ctl::UpdateStatus::fallback;
  ctl::Controller* slots[] = {&c};
  rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
  loop.request_arm(true);
  for (std::uint64_t k = 0; k < 7; ++k) loop.tick(k, 0.0);
  CHECK(loop.fallback_count() == 7);
  CHECK(loop.last().voltage == 2.0);
  CHECK(loop.state() == rt::LoopState::armed);
}

TEST_CASE("disarmed writes 0 V, selecting resets the new controller with the applied voltage", "[loop]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController a(0.002, 3.0);
  ScriptedController b(0.020, -1.0);
  ctl::Controller* slots[] = {&a, &b};
  rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
  loop.tick(0, 0.0);
  CHECK(loop.state() == rt::LoopState::disarmed);
  CHECK(loop.last().voltage == 0.0);
  CHECK(a.updates == 0);
  loop.request_arm(true);
  loop.tick(1, 0.0);
  CHECK(a.resets == 1);
  CHECK(loop.last().voltage == 3.0);
  loop.request_select(1);
  loop.tick(2, 0.0);
  CHECK(b.resets == 1);
  CHECK(b.reset_voltage == 3.0);  // what was applied when it took over
  CHECK(b.updates == 1);          // it runs in the tick it was selected, then every 10 ticks
  CHECK(loop.active_slot() == 1);
  for (std::uint64_t k = 3; k < 22; ++k) loop.tick(k, 0.0);
  CHECK(b.updates == 2);
  loop.request_arm(false);
  loop.tick(22, 0.0);
  CHECK(loop.state() == rt::LoopState::disarmed);
  CHECK(loop.last().voltage == 0.0);
}

TEST_CASE("an operator fault request reaches the safe state at the next tick", "[loop][safety]") {
  hal::SimBackend backend(sim_params());
  backend.configure();
  backend.activate();
  ScriptedController c(0.002, 5.0);
  ctl::Controller* slots[] = {&c};
  rt::ControlLoop loop(rt::LoopConfig{}, backend, slots, 0);
  loop.request_arm(true);
  loop.tick(0, 0.0);
  loop.request_fault(hal::FaultCode::requested);
  CHECK(loop.tick(1, 0.0) == rt::LoopState::faulted);
  CHECK(loop.last().voltage == 0.0);
  CHECK_FALSE(backend.amplifiers_enabled());
}

TEST_CASE("a controller period that is not a multiple of the base period is refused", "[loop]") {
  hal::SimBackend backend(sim_params());
  ScriptedController c(0.003, 0.0);
  ctl::Controller* slots[] = {&c};
  CHECK_THROWS_WITH(rt::ControlLoop(rt::LoopConfig{}, backend, slots, 0),
                    Catch::Contains("not a whole multiple"));
}

TEST_CASE("the SPSC queue keeps order, refuses when full and wraps", "[rt][queue]") {
  base::SpscQueue<int> q(3);
  CHECK(q.capacity() >= 3);
  int pushed = 0;
  while (q.try_push(pushed)) ++pushed;
  CHECK(pushed == static_cast<int>(q.capacity()));
  int v = -1;
  for (int i = 0; i < pushed; ++i) {
    REQUIRE(q.try_pop(v));
    CHECK(v == i);
  }
  CHECK_FALSE(q.try_pop(v));
  for (int round = 0; round < 100; ++round) {
    REQUIRE(q.try_push(round));
    REQUIRE(q.try_pop(v));
    CHECK(v == round);
  }
}

TEST_CASE("the SPSC queue hands every item across threads in order", "[rt][queue]") {
  base::SpscQueue<std::uint64_t> q(64);
  constexpr std::uint64_t kN = 200000;
  std::thread producer([&] {
    for (std::uint64_t i = 0; i < kN; ++i) {
      while (!q.try_push(i)) std::this_thread::yield();
    }
  });
  std::uint64_t expected = 0;
  bool in_order = true;
  while (expected < kN) {
    std::uint64_t v = 0;
    if (q.try_pop(v)) {
      in_order = in_order && v == expected;
      ++expected;
    } else {
      std::this_thread::yield();
    }
  }
  producer.join();
  CHECK(in_order);
}

TEST_CASE("reference profiles: the paper's 80-s run and a step", "[rt]") {
  const auto p = rt::ReferenceProfile::paper_80s();
  constexpr double kDeg = std::numbers::pi / 180.0;
  CHECK(p.duration_s() == Approx(80.0));
  CHECK(p.value_at(0.0) == 0.0);
  CHECK(p.value_at(10.0) == Approx(5 * kDeg));
  CHECK(p.value_at(29.999) == Approx(-5 * kDeg));
  CHECK(p.value_at(55.0) == Approx(40 * kDeg));
  CHECK(p.value_at(65.0) == Approx(-40 * kDeg));
  CHECK(p.value_at(1000.0) == 0.0);
  const auto s = rt::ReferenceProfile::step(0.3);
  CHECK(s.value_at(9.99) == 0.0);
  CHECK(s.value_at(10.0) == 0.3);
  CHECK(s.duration_s() == Approx(70.0));
}
