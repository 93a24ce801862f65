// The real-time runner in-process (no mlockall: it would lock the whole test process): timing histograms,
// the seqlock snapshot, the reference player, skipping whole periods on an overrun, the stop tick's 0 V,
// set-up reporting, and a bumpless controller switch under the real clock.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>
#include <vector>

#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/hal/sim_backend.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = 3.141592653589793 / 180.0;

// Keeps every record in preallocated storage (real-time safe: one store per tick).
class RecordingSink final : public rt::TickSink {
 public:
  explicit RecordingSink(std::size_t capacity) : records_(capacity) {}
  void on_tick(const rt::TickRecord& r) noexcept override {
    const auto n = count_.load(std::memory_order_relaxed);
    if (n < records_.size()) {
      records_[n] = r;
      count_.store(n + 1, std::memory_order_release);
    }
  }
  std::size_t count() const { return count_.load(std::memory_order_acquire); }
  const rt::TickRecord& operator[](std::size_t i) const { return records_[i]; }

 private:
  std::vector<rt::TickRecord> records_;
  std::atomic<std::size_t> count_{0};
};

// Sim backend that stalls once, at a chosen tick, for longer than two periods.
class StallingBackend final : public hal::Backend {
 public:
  StallingBackend(hal::Backend& inner, std::uint64_t stall_tick, double period)
      : inner_(inner), stall_time_(static_cast<double>(stall_tick) * period) {}
  std::string_view name() const noexcept override { return "stalling"; }
  void configure() override { inner_.configure(); }
  void activate() override { inner_.activate(); }
  hal::IoStatus read(double now_s, hal::Measurement& out) noexcept override {
    if (!stalled_ && now_s >= stall_time_) {
      stalled_ = true;
      const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(7000);
      while (std::chrono::steady_clock::now() < until) {
      }
    }
    return inner_.read(now_s, out);
  }
  hal::IoStatus write(const hal::Command& c) noexcept override { return inner_.write(c); }
  void deactivate() noexcept override { inner_.deactivate(); }
  void cleanup() noexcept override { inner_.cleanup(); }
  const hal::Fault& fault() const noexcept override { return inner_.fault(); }
  int pitch_counts_per_rev() const noexcept override { return inner_.pitch_counts_per_rev(); }

 private:
  hal::Backend& inner_;
  double stall_time_;
  bool stalled_ = false;
};

rt::RealtimeParams test_params() {
  rt::RealtimeParams p;
  p.priority = 0;  // SCHED_OTHER: the in-process tests must not depend on privileges
  p.lock_memory = false;
  p.hold_dma_latency = false;
  return p;
}

struct Bench {
  config::SystemConfig config = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  hal::SimBackend sim{config.sim};
  ctl::LqiController lqi{config.section<ctl::LqiParams>("lqi")};
  std::vector<ctl::Controller*> controllers{&lqi};
  rt::ReferencePlayer reference{{rt::ReferenceProfile::paper_80s()}, 0.002};
  Bench() {
    sim.configure();
    sim.activate();
  }
};

}  // namespace

TEST_CASE("TimingHistogram: percentiles as bucket floors with exact max and overflow", "[realtime]") {
  rt::TimingHistogram h(1000, 100);               // 1 µs buckets up to 100 µs
  for (int i = 0; i < 98; ++i) h.record(10'400);  // 10.4 µs
  h.record(50'900);
  h.record(250'000);  // beyond the range
  const auto s = h.summary();
  CHECK(s.count == 100);
  CHECK(s.overflow == 1);
  CHECK(s.p50_us == Approx(10.0));
  CHECK(s.p99_us == Approx(50.0));  // the 99th of 100 samples is the 50.9 µs one
  CHECK(s.max_us == Approx(250.0));
  CHECK(s.mean_us == Approx((98 * 10.4 + 50.9 + 250.0) / 100.0));
  CHECK(h.quantile_us(1.0) == Approx(250.0));  // beyond the last bucket: the max
  // One walk for several quantiles gives what one walk each gives.
  const std::array<double, 5> qs{0.0, 0.5, 0.98, 0.99, 1.0};
  std::array<double, 5> all{};
  h.quantiles_us(qs, all);
  for (std::size_t k = 0; k < qs.size(); ++k) CHECK(all[k] == h.quantile_us(qs[k]));
  CHECK(all[2] == Approx(10.0));
  h.record(-5);
  CHECK(h.buckets()[0] == 1);  // negative counts as 0
}

TEST_CASE("SeqlockCell never returns a torn record", "[realtime]") {
  struct Wide {
    std::uint64_t a, b, c, d, e, f, g, h;
  };
  base::SeqlockCell<Wide> cell;
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    for (std::uint64_t i = 1; !stop.load(std::memory_order_relaxed); ++i)
      cell.publish({i, i, i, i, i, i, i, i});
  });
  std::uint64_t torn = 0;
  std::uint64_t last = 0;
  bool monotonic = true;
  // At least 200 000 reads, and until the writer has run (it may start late on a loaded machine).
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0;
       k < 200000 || (last < 1000 && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(20)); ++k) {
    const Wide w = cell.read();
    if (!(w.a == w.b && w.b == w.c && w.c == w.d && w.d == w.e && w.e == w.f && w.f == w.g && w.g == w.h))
      ++torn;
    monotonic = monotonic && w.a >= last;
    last = w.a;
  }
  stop = true;
  writer.join();
  CHECK(torn == 0);
  CHECK(monotonic);
  CHECK(last >= 1000);
}

TEST_CASE("ReferencePlayer plays a profile from the tick that applies the request", "[realtime]") {
  rt::ReferencePlayer player(
      {rt::ReferenceProfile::paper_80s(), rt::ReferenceProfile::step(10 * kDeg, 1.0, 1.0)}, 0.002, 3 * kDeg);
  CHECK(player.reference_at(0) == Approx(3 * kDeg));
  REQUIRE(player.request_profile(0));
  CHECK(player.reference_at(100) == Approx(0.0));                // profile t = 0
  CHECK(player.reference_at(100 + 5000) == Approx(5 * kDeg));    // t = 10 s: second segment
  CHECK(player.reference_at(100 + 12500) == Approx(-5 * kDeg));  // t = 25 s: third segment
  CHECK(player.status().profile == 0);
  CHECK(player.status().profile_elapsed_s == Approx(25.0));
  CHECK_FALSE(player.status().profile_finished);
  CHECK(player.reference_at(100 + 50000) == Approx(0.0));  // after 80 s the last value holds
  CHECK(player.status().profile_finished);
  REQUIRE(player.request_constant(7 * kDeg));
  CHECK(player.reference_at(60000) == Approx(7 * kDeg));
  CHECK(player.status().profile == -1);
  CHECK(player.find("step").value() == 1);
  CHECK_FALSE(player.find("nope").has_value());
}

TEST_CASE("RealtimeRunner runs to its stop tick and commands 0 V last and measures itself", "[realtime]") {
  Bench b;
  rt::ControlLoop loop(b.config.loop, b.sim, b.controllers, 0);
  RecordingSink sink(1000);
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeRunner runner(loop, b.reference, test_params(), sinks, /*stop_tick=*/299);
  b.reference.request_constant(10 * kDeg);
  loop.request_arm(true);
  const auto& setup = runner.start();
  CHECK(setup.degraded());  // priority 0 → SCHED_OTHER, reported
  CHECK(setup.problems.front().find("SCHED_OTHER") != std::string::npos);
  const auto t0 = std::chrono::steady_clock::now();
  CHECK(runner.join() == rt::RunnerExit::duration);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto& stats = runner.stats();
  const std::size_t n = sink.count();
  REQUIRE(n == stats.ticks.load());
  // 300 periods of 2 ms: executed + skipped = the last tick + 1, and it took about 0.6 s of wall time. The
  // last tick is 299 unless a host stall spanned it (10–100 ms on this VM): then the first tick after it
  // is the stop tick (see "a stall across the stop tick" below).
  const auto& last = sink[n - 1];
  CHECK(n + stats.skipped_periods.load() == last.sample.tick + 1);
  CHECK(wall > 0.55);
  CHECK(wall < 5.0);
  CHECK(last.final);
  CHECK(last.sample.tick >= 299);
  CHECK(sink[n - 2].sample.tick < 299);  // the first tick at or after the stop tick is the last
  CHECK(last.sample.voltage == 0.0);
  CHECK(last.sample.state == rt::LoopState::disarmed);
  CHECK(sink[n - 2].sample.state == rt::LoopState::armed);
  CHECK(runner.latest().seq == n - 1);
  for (std::size_t i = 0; i < n; ++i) REQUIRE(sink[i].seq == i);
  // The in-product measurement saw every tick.
  CHECK(stats.wakeup.summary().count == n);
  CHECK(stats.read.summary().count == n);
  CHECK(stats.control.summary().count == n - 1);  // the controller does not run in the stop tick
  CHECK(stats.wakeup.summary().max_us >= stats.wakeup.summary().p99_us);
  CHECK(stats.read.summary().p50_us < 100.0);
}

TEST_CASE("RealtimeRunner skips whole periods after an overrun and keeps the plant in real time",
          "[realtime]") {
  Bench b;
  StallingBackend stalling(b.sim, /*stall_tick=*/100, 0.002);
  rt::ControlLoop loop(b.config.loop, stalling, b.controllers, 0);
  RecordingSink sink(1000);
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeRunner runner(loop, b.reference, test_params(), sinks, /*stop_tick=*/249);
  loop.request_arm(true);
  runner.start();
  REQUIRE(runner.join() == rt::RunnerExit::duration);
  const std::size_t n = sink.count();
  // Find the stalled tick (7 ms busy): the next executed tick is ≥ 4 periods later.
  std::size_t jump_at = 0;
  for (std::size_t i = 1; i < n; ++i) {
    if (sink[i - 1].sample.tick >= 100 && sink[i].sample.tick - sink[i - 1].sample.tick >= 4) {
      jump_at = i;
      break;
    }
  }
  REQUIRE(jump_at > 0);
  CHECK(sink[jump_at].overruns >= 1);
  CHECK(runner.stats().overruns.load() >= 1);
  CHECK(runner.stats().skipped_periods.load() >= 3);
  // Invariant: tick index = executed ticks + skipped periods (the index follows the clock).
  CHECK(sink[n - 1].sample.tick == sink[n - 1].seq + runner.stats().skipped_periods.load());
  // The stop tick, or the first tick after it when a host stall spanned it.
  CHECK(sink[n - 1].sample.tick >= 249);
  CHECK(sink[n - 2].sample.tick < 249);
  CHECK(sink[n - 1].sample.voltage == 0.0);
}

TEST_CASE("RealtimeRunner: a stall across the stop tick ends the run on the first tick after it, at 0 V",
          "[realtime]") {
  // What a host stall did to the two tests above when it spanned their stop tick (they expected it exactly):
  // the 7-ms stall at tick 298 skips 299, and the run ends on the next tick it executes, commanding 0 V.
  Bench b;
  StallingBackend stalling(b.sim, /*stall_tick=*/298, 0.002);
  rt::ControlLoop loop(b.config.loop, stalling, b.controllers, 0);
  RecordingSink sink(1000);
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeRunner runner(loop, b.reference, test_params(), sinks, /*stop_tick=*/299);
  b.reference.request_constant(10 * kDeg);
  loop.request_arm(true);
  runner.start();
  REQUIRE(runner.join() == rt::RunnerExit::duration);
  const std::size_t n = sink.count();
  const auto& last = sink[n - 1];
  CHECK(sink[n - 2].sample.tick < 299);
  CHECK(last.sample.tick >= 299);
  // 299 itself was skipped, unless a host stall had already skipped 298 (then the stall fell on 299).
  if (sink[n - 2].sample.tick == 298) CHECK(last.sample.tick > 299);
  CHECK(last.final);
  CHECK(last.sample.voltage == 0.0);
  CHECK(last.sample.state == rt::LoopState::disarmed);
  CHECK(n + runner.stats().skipped_periods.load() == last.sample.tick + 1);
}

TEST_CASE("RealtimeRunner: SCHED_FIFO either holds or the refusal names its cause", "[realtime]") {
  Bench b;
  rt::ControlLoop loop(b.config.loop, b.sim, b.controllers, 0);
  auto params = test_params();
  params.priority = 10;
  rt::RealtimeRunner runner(loop, b.reference, params, {}, /*stop_tick=*/5);
  const auto& setup = runner.start();
  if (setup.sched_fifo) {
    CHECK(setup.priority == 10);
    CHECK_FALSE(setup.degraded());
  } else {
    REQUIRE(setup.degraded());
    CHECK(setup.problems.front().find("SCHED_FIFO priority 10 refused") != std::string::npos);
    CHECK((setup.problems.front().find("RLIMIT_RTPRIO") != std::string::npos ||
           setup.problems.front().find("real-time budget") != std::string::npos));
  }
  CHECK(runner.join() == rt::RunnerExit::duration);
}

TEST_CASE("RealtimeRunner with require: a refused set-up is fatal before the first tick", "[realtime]") {
  Bench b;
  rt::ControlLoop loop(b.config.loop, b.sim, b.controllers, 0);
  auto params = test_params();
  params.cpu = 1000;  // no such CPU
  params.require = true;
  rt::RealtimeRunner runner(loop, b.reference, params, {});
  try {
    runner.start();
    FAIL("start() should have thrown");
  } catch (const rt::RealtimeSetupError& e) {
    const std::string what = e.what();
    CHECK(what.find("CPU 1000") != std::string::npos);
    CHECK(what.find("rt.require") != std::string::npos);
  }
  CHECK(runner.exit_reason() == rt::RunnerExit::aborted);
  CHECK(runner.heartbeat() == 0);
}

namespace {

// The record indices [from, to] follow each other with no skipped period between them.
bool no_skips(const RecordingSink& sink, std::size_t from, std::size_t to) {
  for (std::size_t i = from + 1; i <= to; ++i) {
    if (sink[i].sample.tick != sink[i - 1].sample.tick + 1) return false;
  }
  return true;
}

// Periods skipped between record indices from and to.
std::uint64_t skipped_in(const RecordingSink& sink, std::size_t from, std::size_t to) {
  return sink[to].sample.tick - sink[from].sample.tick - (to - from);
}

}  // namespace

TEST_CASE("Switching controllers under the real clock is bumpless", "[realtime]") {
  // Bumpless transfer is judged on switches with no skipped period around them. A host stall (this VM has
  // 10–100 ms ones) moves the beam while the voltage is held and, in tracking mode, resets the idle
  // controller's observer (LqiController::track: a gap over two periods starts it again at [θ, 0, 0]); its
  // disturbance estimate then needs ≈ 1 s to return (observer poles −4…−6 rad/s), and a switch inside that
  // second hands over with a holding voltage off by that error: 1.13 V and 6.6 V jumps were seen under load,
  // 0.05 V without. That is the stall's effect, which the runner reports as skipped periods, not a bump.
  // So the test switches back and forth and judges each switch with every period run in [s − 1 s, s + 50 ms]
  // and at most 50 ms lost in [s, s + 0.5 s] on the bounds a bump must exceed. Every switch, judged or not,
  // must keep the 0.5-s means within kLostState: a switch that loses the controller's state (integrator at
  // 0) moved them by 5–7 V, stalls by up to 1.64 V (measured under stress-ng --cpu 4 beside two builds).
  Bench b;
  auto stiff_params = b.config.section<ctl::LqiParams>("lqi");
  stiff_params.q = {40.0, 1.0, 400.0};  // a different design: a raw switch would jump
  ctl::LqiController stiff(stiff_params);
  std::vector<ctl::Controller*> both{&b.lqi, &stiff};
  rt::ControlLoop loop(b.config.loop, b.sim, both, 0);
  constexpr std::uint64_t kFirstSwitch = 2500;  // steady state at 10° after ≈ 5 s of loop time
  constexpr std::uint64_t kSpacing = 800;       // 1.6 s: the window before the next switch fits
  constexpr int kMaxSwitches = 12;
  constexpr int kCleanSwitches = 3;
  constexpr std::size_t kSettle = 500;       // 1 s before the switch: the observer's settling after a stall
  constexpr std::size_t kWindow = 250;       // 0.5-s means on either side
  constexpr double kLostState = 3.0;         // V, see above
  constexpr std::size_t kNear = 25;          // 50 ms either side of the switch tick: every period ran
  constexpr std::uint64_t kMaxSkipped = 25;  // at most 50 ms lost in [s, s + 0.5 s]
  constexpr std::uint64_t kStop = kFirstSwitch + kMaxSwitches * kSpacing + 600;
  RecordingSink sink(kStop + 1);
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeRunner runner(loop, b.reference, test_params(), sinks, kStop);
  b.reference.request_constant(10 * kDeg);
  loop.request_arm(true);
  runner.start();

  // The switches: record index of the first tick of the new controller, and whether its window was clean.
  struct Switch {
    std::size_t at;
    bool clean;
  };
  std::vector<Switch> switches;
  std::size_t scanned = 1;
  int clean = 0;
  auto scan = [&] {
    const std::size_t n = sink.count();
    for (; scanned < n; ++scanned) {
      if (sink[scanned].sample.controller_slot == sink[scanned - 1].sample.controller_slot) continue;
      const std::size_t s = scanned;
      if (s + kWindow >= n) break;  // its after-window is not in yet: look again later
      const bool ok = s >= kSettle && no_skips(sink, s - kSettle, s + kNear) &&
                      skipped_in(sink, s, s + kWindow) <= kMaxSkipped;
      switches.push_back({s, ok});
      if (ok) ++clean;
    }
  };
  for (int j = 0; j < kMaxSwitches && clean < kCleanSwitches && !runner.finished(); ++j) {
    const std::uint64_t due = kFirstSwitch + static_cast<std::uint64_t>(j) * kSpacing;
    while (runner.latest().sample.tick < due && !runner.finished())
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    loop.request_select(static_cast<std::size_t>((j + 1) % 2));
    while (runner.latest().sample.tick < due + kWindow + 10 && !runner.finished())
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    scan();
  }
  runner.request_stop();
  REQUIRE(runner.join() != rt::RunnerExit::faulted);
  scan();

  const std::size_t n = sink.count();
  for (const Switch& sw : switches) {
    const std::size_t s = sw.at;
    const double jump = std::abs(sink[s].sample.voltage - sink[s - 1].sample.voltage);
    double before = 0.0, after = 0.0;
    for (std::size_t i = s - kWindow; i < s; ++i) before += sink[i].sample.voltage / kWindow;
    for (std::size_t i = s; i < s + kWindow; ++i) after += sink[i].sample.voltage / kWindow;
    // The skipped periods in the window, for the record: a judged switch has none.
    const std::size_t from = s >= kSettle ? s - kSettle : 0;
    const std::uint64_t skipped = skipped_in(sink, from, std::min(s + kWindow, n - 1));
    std::printf(
        "switch %u→%u at tick %llu: u %.3f → %.3f V (jump %.3f V), 0.5-s means %.3f → %.3f V, pitch %.2f "
        "deg, "
        "%llu skipped periods in [s − 1 s, s + 0.5 s]%s\n",
        static_cast<unsigned>(sink[s - 1].sample.controller_slot),
        static_cast<unsigned>(sink[s].sample.controller_slot),
        static_cast<unsigned long long>(sink[s].sample.tick), sink[s - 1].sample.voltage,
        sink[s].sample.voltage, jump, before, after, sink[s - 1].sample.pitch_rad / kDeg,
        static_cast<unsigned long long>(skipped), sw.clean ? "" : ": not judged");
    CHECK(std::abs(after - before) < kLostState);
    if (!sw.clean) continue;
    INFO("switch at tick " << sink[s].sample.tick);
    CHECK(std::abs(sink[s - 1].sample.pitch_rad / kDeg - 10.0) < 0.5);  // it was at steady state
    // The stiff design's quantisation chatter (the 0.18° encoder step times its larger gain) moves 50-ms
    // means by up to ≈ 1 V on its own (measured 1.05 V once in CI); over 250 ticks it averages out, while a
    // bump — a different steady-state voltage — would not.
    // The one-tick jump from the default design only: the stiff design's own tick-to-tick chatter is ≈ 1 V
    // (3.37 V at one encoder step below 10°, against its 2.1-V mean), and the default design taking over
    // holds the mean, as its bumpless preset (the holding voltage) should.
    if (sink[s - 1].sample.controller_slot == 0) CHECK(jump < 1.0);
    CHECK(std::abs(after - before) < 1.0);
  }
  std::printf("%zu switches, %d judged (window clean of stalls), %llu skipped periods in all\n",
              switches.size(), clean, static_cast<unsigned long long>(runner.stats().skipped_periods.load()));
  // A host that stalls in every second (load 8–16 on 2 cores: 0.5–60 % of this SCHED_OTHER thread's
  // periods lost) leaves few clean windows: said, not failed; the kLostState check above still applies.
  const double lost = static_cast<double>(runner.stats().skipped_periods.load()) /
                      static_cast<double>(sink[n - 1].sample.tick + 1);
  if (clean < kCleanSwitches)
    WARN("only " << clean << " switches judged: the host took " << 100.0 * lost << " % of the periods");
  CHECK(!switches.empty());
}
