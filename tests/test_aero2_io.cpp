// The aero2 backend's I/O against the emulated libhil (issue 12): one read and one write transaction per
// tick, the error-text look-up (libhil, then Quanser's common runtime library, else numeric codes), the
// watchdog's timing (cleared after open, started at the first tick), and the hardware clock (the board's
// reader task paces the loop and reports the samples it overwrote while the process stalled).
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <string>
#include <thread>
#include <vector>

#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/hal/aero2_backend.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"

using namespace aero2;
using aero2::hil_test::all_zero;
using aero2::hil_test::check_safe_end;
using aero2::hil_test::check_safe_start;
using aero2::hil_test::find_event;
using aero2::hil_test::HilCall;
using aero2::hil_test::index_of_last;
using aero2::hil_test::ScopedEnv;
using aero2::hil_test::TempDir;

namespace {

constexpr double kPeriod = 0.002;

hal::Aero2Params emulated_params(
    const std::filesystem::path& library = aero2::hil_test::emulated_hil_path()) {
  hal::Aero2Params p;
  p.library = library.string();
  p.usb_check = false;
  return p;
}

const HilCall& close_call(const std::vector<HilCall>& calls) {
  const std::size_t i = index_of_last(calls, "hil_close");
  REQUIRE(i < calls.size());
  return calls[i];
}

unsigned long long count_arg(const HilCall& c, const std::string& key) {
  const std::string v = c.arg(key);
  REQUIRE_FALSE(v.empty());
  return std::stoull(v);
}

}  // namespace

TEST_CASE("aero2 I/O: a tick in immediate mode is one hil_read and one hil_write", "[aero2][io]") {
  TempDir dir("io1");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}});
  hal::Aero2Params p = emulated_params();
  p.watchdog_timeout_s = 0.05;
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  hal::Measurement m;
  constexpr int kTicks = 500;
  for (int k = 0; k < kTicks; ++k) {
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{k < 250 ? 3.0 : -3.0}) == hal::IoStatus::ok);
  }
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  const HilCall& close = close_call(calls);
  // Every completed tick (the last one ends with the safe stop and is not tallied).
  CHECK(count_arg(close, "tallied_cycles") == kTicks - 1);
  CHECK(count_arg(close, "max_reads_per_cycle") == 1);
  CHECK(count_arg(close, "max_writes_per_cycle") == 1);
  // The watchdog: started at the first tick, then reloaded at the first tick ≥ timeout/4 = 12.5 ms after the
  // last reload, i.e. every 7th tick (14 ms): 499 / 7 = 71 reloads; never two calls of that class in a tick.
  CHECK(count_arg(close, "max_other_per_cycle") == 1);
  CHECK(count_arg(close, "reloads") == 71);
  // The per-tick read and write are the combined calls, carrying the documented channels.
  int via_read = 0, via_write = 0;
  for (const auto& c : calls) {
    if (c.arg("via") == "hil_read") ++via_read;
    if (c.arg("via") == "hil_write") ++via_write;
    if (c.name == "hil_read_encoder") CHECK(c.arg("ch") == "2");
    if (c.name == "hil_read_analog") CHECK(c.arg("ch") == "0,1");
    // The rate channel every tick; the accelerometer only in configure's level check (before any tick).
    if (c.name == "hil_read_other")
      CHECK((c.arg("ch") == "14002" || (c.arg("ch") == "4000,4001,4002" && c.arg("via").empty())));
  }
  CHECK(via_read == 3 * kTicks);  // encoder, analog and other lines of each hil_read
  CHECK(via_write >= kTicks);
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
}

TEST_CASE("aero2 I/O: the emulated per-transaction latency is charged once per call", "[aero2][io]") {
  // 300 µs per transaction: a tick (read + write) costs 0.6 ms, a tick with a watchdog reload 0.9 ms.
  ScopedEnv env(std::vector<std::pair<std::string, std::string>>{{"AERO2_HIL_EMU_TRANSACTION_US", "300"}});
  hal::Aero2Params p = emulated_params();
  p.watchdog_timeout_s = 0.05;
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  hal::Measurement m;
  std::vector<double> tick_ms;
  for (int k = 0; k < 200; ++k) {
    const auto t0 = std::chrono::steady_clock::now();
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{1.0}) == hal::IoStatus::ok);
    tick_ms.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  b.cleanup();
  std::sort(tick_ms.begin(), tick_ms.end());
  // Lower bounds only (the latency is a floor by construction; load can only add): every tick costs its read
  // and its write, and the 200 ticks together at least their 400 transactions plus the reloads (every 7th
  // tick: 28) and the watchdog start.
  CHECK(tick_ms.front() >= 0.6);
  double total_ms = 0.0;
  for (double t : tick_ms) total_ms += t;
  CHECK(total_ms >= (400 + 28 + 1) * 0.3);
}

TEST_CASE("aero2 SDK: without libhil the message names Quanser's current SDK (quanser-sdk)",
          "[aero2][load]") {
  hal::Aero2Backend b(emulated_params("/nonexistent/quanser/libhil.so"));
  try {
    b.configure();
    FAIL("configure() succeeded without libhil");
  } catch (const hal::Error& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK(m.find('\n') == std::string::npos);  // one line
    CHECK_THAT(m, Catch::Contains("`quanser-sdk`") &&
                      Catch::Contains("hil_sdk_linux does not support the Aero 2") &&
                      Catch::Contains("aero2.library") && Catch::Contains("/nonexistent/quanser/libhil.so"));
  }
}

TEST_CASE("aero2 SDK: msg_get_error_messageA from libhil, from libquanser_common, or numeric codes",
          "[aero2][load]") {
  const TempDir nomsg_dir("nomsg");
  struct Case {
    std::filesystem::path library;
    std::string source;  // HilLibrary::error_text_source()
    std::string text;    // in the open failure's message
  };
  const std::vector<Case> cases = {
      {aero2::hil_test::emulated_hil_path(), "libhil", "emulated libhil: the board could not be opened"},
      // The text comes from the common runtime library libhil_common.so depends on.
      {aero2::hil_test::build_lib_dir() / "libhil_common.so", "libhil",
       "emulated libquanser_common: the board could not be opened"},
      // Copied to a folder of its own: next to the build's emulated libquanser_common.so it would find that.
      {nomsg_dir.path() / "libhil_nomsg.so", "",
       "HIL error -10001 (no msg_get_error_messageA in libhil or libquanser_common.so: numeric code only)"},
  };
  std::filesystem::copy_file(aero2::hil_test::build_lib_dir() / "libhil_nomsg.so",
                             nomsg_dir / "libhil_nomsg.so");
  for (const auto& c : cases) {
    DYNAMIC_SECTION(c.library.filename().string()) {
      {
        const hal::HilLibrary lib(c.library.string());
        CHECK(lib.error_text_source() == c.source);
        CHECK((lib.fn().get_error_message != nullptr) == !c.source.empty());
      }
      ScopedEnv env(std::vector<std::pair<std::string, std::string>>{{"AERO2_HIL_EMU_FAIL_OPEN", "1"}});
      hal::Aero2Backend b(emulated_params(c.library));
      REQUIRE_THROWS_WITH(b.configure(), Catch::Contains(c.text) && Catch::Contains("(HIL error -10001)"));
    }
  }
  SECTION("without the error text the backend still runs") {
    hal::Aero2Backend b(emulated_params(nomsg_dir.path() / "libhil_nomsg.so"));
    b.configure();
    b.activate();
    hal::Measurement m;
    for (int k = 0; k < 10; ++k) {
      REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
      REQUIRE(b.write(hal::Command{1.0}) == hal::IoStatus::ok);
    }
    b.cleanup();
  }
}

TEST_CASE("aero2 watchdog: cleared right after hil_open, so a killed run's expired watchdog does not block",
          "[aero2][watchdog]") {
  TempDir dir("wdclear");
  ScopedEnv env(
      {{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_WATCHDOG_EXPIRED_AT_OPEN", "1"}});
  hal::Aero2Backend b(emulated_params());
  b.configure();  // without the clear, the first write (0 V) is refused: outputs protected
  b.activate();
  hal::Measurement m;
  for (int k = 0; k < 20; ++k) {
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{1.0}) == hal::IoStatus::ok);
  }
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  REQUIRE(calls.size() > 2);
  CHECK(calls[0].name == "hil_open");
  CHECK(calls[1].name == "hil_watchdog_clear");
  CHECK(calls[1].ok());
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
}

TEST_CASE("aero2 watchdog: a 50-ms watchdog does not trip when the loop starts 200 ms after configure",
          "[aero2][watchdog]") {
  TempDir dir("wddelay");
  ScopedEnv env(
      {{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_WATCHDOG_CLOCK", "wall"}});
  hal::Aero2Params p = emulated_params();
  p.watchdog_timeout_s = 0.05;
  hal::Aero2Backend b(p);
  b.configure();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));  // e.g. mlockall, the loop thread's start
  b.activate();
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  CHECK_FALSE(b.watchdog_running());
  CHECK_FALSE(b.amplifiers_enabled());
  hal::Measurement m;
  // 100 ticks at the loop's pace (2 ms each). The watchdog runs on the wall clock here, so the loop time
  // given to read() is wall time too: a tick a loaded machine delays reloads as soon as it runs, as the real
  // runner's skipped periods do.
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < 100; ++k) {
    std::this_thread::sleep_until(start + std::chrono::milliseconds(2 * k));
    const double now_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    REQUIRE(b.read(now_s, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{1.0}) == hal::IoStatus::ok);
    CHECK(b.watchdog_running());
  }
  CHECK(b.amplifiers_enabled());
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(find_event(calls, "watchdog_expired") == nullptr);
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
}

TEST_CASE("aero2 watchdog: a loop that stalls after its start trips it, and the outputs drop",
          "[aero2][watchdog]") {
  TempDir dir("wdstall");
  ScopedEnv env(
      {{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_WATCHDOG_CLOCK", "wall"}});
  hal::Aero2Params p = emulated_params();
  p.watchdog_timeout_s = 0.05;
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  hal::Measurement m;
  const auto start = std::chrono::steady_clock::now();
  int k = 0;
  for (; k < 50; ++k) {
    std::this_thread::sleep_until(start + std::chrono::milliseconds(2 * k));
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{6.0}) == hal::IoStatus::ok);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(150));  // the stall: three timeouts
  // The next tick (loop time advanced by the stall) sees the expiry, at its read or its write.
  const double t = k * kPeriod + 0.15;
  const bool tripped =
      b.read(t, m) == hal::IoStatus::fault || b.write(hal::Command{6.0}) == hal::IoStatus::fault;
  CHECK(tripped);
  CHECK(b.fault().code == hal::FaultCode::watchdog_expired);
  CHECK_THAT(std::string(b.fault().message()), Catch::Contains("watchdog had expired (timeout 50 ms)"));
  CHECK_FALSE(b.amplifiers_enabled());
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  // The board itself dropped the outputs when it expired: 0 V, amplifiers off, LED fault colour.
  const HilCall* ev = find_event(calls, "watchdog_expired");
  REQUIRE(ev != nullptr);
  CHECK(all_zero(ev->arg("ao")));
  CHECK(all_zero(ev->arg("do")));
  CHECK(ev->arg("led") == "1.000000,0.000000,0.000000");
  CHECK(check_safe_end(calls) == "");
}

TEST_CASE("aero2 hardware clock: the reader task reports the samples it overwrote while the process stalled",
          "[aero2][clock]") {
  TempDir dir("clk1");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_LOG_READS", "0"}});
  hal::Aero2Params p = emulated_params();
  p.clock_buffer_samples = 2;
  p.watchdog_timeout_s = 2.0;  // about the reader task: a loaded machine's hiccups must not trip the watchdog
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  b.prepare_sample_clock(kPeriod);
  hal::Measurement m;
  std::uint64_t skipped_before = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < 50; ++k) {
    skipped_before += b.wait_sample();
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{0.0}) == hal::IoStatus::ok);
  }
  const double paced_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // 50 samples at 2 ms: the reads blocked for the board (≥ 49 periods: the first sample is one period in).
  CHECK(paced_s >= 0.098);
  const auto stall_start = std::chrono::steady_clock::now();
  std::this_thread::sleep_for(std::chrono::milliseconds(40));  // the stall: 20 periods (or more, if loaded)
  const std::uint64_t skipped = b.wait_sample();
  const double stalled_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - stall_start).count();
  // ≥ 20 periods passed, the buffer kept the newest 2: at least 18 were overwritten, and no more than the
  // periods that actually passed (plus the one in progress).
  CHECK(skipped >= 18);
  CHECK(static_cast<double>(skipped) <= stalled_s / kPeriod + 1.0);
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(find_event(calls, "task_overflow") != nullptr);
  CHECK(count_arg(close_call(calls), "task_overflows") == skipped + skipped_before);
}

namespace {

class CountingSink final : public rt::TickSink {
 public:
  explicit CountingSink(std::uint64_t stall_at_seq) : stall_at_(stall_at_seq) {}
  void on_tick(const rt::TickRecord& r) noexcept override {
    last_k_.store(r.sample.tick, std::memory_order_relaxed);
    const auto now = std::chrono::steady_clock::now();
    if (r.seq == 0) first_ = now;
    last_ = now;
    if (r.seq < kMaxTicks) {
      t_[r.seq] = std::chrono::duration<double>(now.time_since_epoch()).count();
      k_[r.seq] = r.sample.tick;
      late_us_[r.seq] = r.wakeup_latency_us;
      n_ = r.seq + 1;
    }
    // A one-off stall of the loop thread (only a test sink may do this).
    if (r.seq == stall_at_) std::this_thread::sleep_for(std::chrono::milliseconds(30));
  }
  std::uint64_t last_k() const { return last_k_.load(std::memory_order_relaxed); }
  // CLOCK_MONOTONIC seconds from the first tick to the last (read after join()).
  double span_s() const { return std::chrono::duration<double>(last_ - first_).count(); }
  // The loop's period in CLOCK_MONOTONIC seconds per tick index, between the first and the last tick that
  // started within 300 us of its sample's arrival: a loaded machine starts some ticks late (they catch up on
  // buffered samples), which would shorten or stretch a plain first-to-last span (read after join()).
  double on_time_period_s() const {
    std::size_t first = n_, last = n_;
    for (std::size_t i = 0; i < n_; ++i) {
      if (late_us_[i] > 300.0F) continue;
      if (first == n_) first = i;
      last = i;
    }
    if (first == n_ || k_[last] <= k_[first]) return 0.0;
    return (t_[last] - t_[first]) / static_cast<double>(k_[last] - k_[first]);
  }

 private:
  std::uint64_t stall_at_;
  std::atomic<std::uint64_t> last_k_{0};
  std::chrono::steady_clock::time_point first_{}, last_{};
  static constexpr std::size_t kMaxTicks = 1000;
  std::vector<double> t_ = std::vector<double>(kMaxTicks);  // preallocated: on_tick only stores
  std::vector<std::uint64_t> k_ = std::vector<std::uint64_t>(kMaxTicks);
  std::vector<float> late_us_ = std::vector<float>(kMaxTicks);
  std::size_t n_ = 0;
};

struct ClockRun {
  double wall_s = 0.0;    // start() to join()
  double span_s = 0.0;    // first tick to last tick
  double period_s = 0.0;  // CLOCK_MONOTONIC per tick index, between on-time ticks
  std::uint64_t ticks = 0, overruns = 0, skipped = 0, last_k = 0;
  double max_latency_us = 0.0;
  std::string fault;
  rt::RunnerExit exit = rt::RunnerExit::running;
};

// The runner on `rt.clock: hardware` over the emulated board for stop_tick ticks of loop time.
ClockRun run_hardware_clock(const std::string& board_clock_scale, std::uint64_t stop_tick,
                            std::uint64_t stall_at) {
  TempDir dir("clk2");
  const auto cfg_path = aero2::hil_test::write_file(dir / "bench.yaml", aero2::hil_test::bench_yaml("aero2"));
  auto cfg = config::load_system_config(cfg_path);
  cfg.aero2.watchdog_timeout_s = 2.0;  // about pacing: a loaded machine's hiccups must not trip the watchdog
  ScopedEnv env(
      {{"AERO2_HIL_EMU_CONFIG", cfg_path.string()}, {"AERO2_HIL_EMU_BOARD_CLOCK_SCALE", board_clock_scale}});
  hal::Aero2Backend backend(cfg.aero2);
  ctl::LqiController lqi(cfg.section<ctl::LqiParams>("lqi"));
  lqi.prepare(ctl::ExecutionMode::real_time);
  ctl::Controller* slots[] = {&lqi};
  rt::ControlLoop loop(cfg.loop, backend, slots, 0);
  rt::ReferencePlayer reference({rt::ReferenceProfile::constant(0.0, 1000.0)}, cfg.loop.base_period_s);
  CountingSink sink(stall_at);
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeParams params;
  params.clock = rt::LoopClock::hardware;
  params.priority = 0;
  params.lock_memory = false;
  params.hold_dma_latency = false;
  backend.configure();
  backend.activate();
  ClockRun out;
  {
    rt::RealtimeRunner runner(loop, reference, params, sinks, stop_tick);
    runner.use_sample_clock(backend);
    const auto t0 = std::chrono::steady_clock::now();
    runner.start();
    out.exit = runner.join();
    out.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    out.ticks = runner.stats().ticks.load();
    out.overruns = runner.stats().overruns.load();
    out.skipped = runner.stats().skipped_periods.load();
    out.max_latency_us = runner.stats().wakeup.summary().max_us;
  }
  out.last_k = sink.last_k();
  out.span_s = sink.span_s();
  out.period_s = sink.on_time_period_s();
  out.fault = loop.fault().message();
  backend.cleanup();
  return out;
}

}  // namespace

TEST_CASE("aero2 hardware clock: the runner is paced by the board's clock, not the CPU's", "[aero2][clock]") {
  // 2 ms of board time per tick. A board clock 5 % fast makes a tick 2/1.05 = 1.905 ms of CLOCK_MONOTONIC; a
  // loop paced by the CPU's clock would show 2.000 ms, as the nominal board does. Measured between the first
  // and the last on-time tick (about 1 s apart, each within 300 us of its sample): +-20 us is 1 % of a
  // period, ten times what the two 300-us windows can add over 500 ticks. (A board slower than
  // CLOCK_MONOTONIC by more than the runner's 100-ppm drift allowance would read as growing lateness: real
  // crystals are within ~50 ppm, so the slow case is not exercised with an exaggerated 5 %.)
  const ClockRun fast = run_hardware_clock("1.05", 499, ~std::uint64_t{0});
  const ClockRun nominal = run_hardware_clock("1.0", 499, ~std::uint64_t{0});
  INFO("faults: '" << fast.fault << "', '" << nominal.fault << "'");
  INFO("fast: period " << fast.period_s * 1e3 << " ms, span " << fast.span_s << " s; nominal: period "
                       << nominal.period_s * 1e3 << " ms, span " << nominal.span_s << " s");
  CHECK(fast.exit == rt::RunnerExit::duration);
  CHECK(nominal.exit == rt::RunnerExit::duration);
  CHECK(fast.period_s == Approx(0.002 / 1.05).margin(20e-6));
  CHECK(nominal.period_s == Approx(0.002).margin(20e-6));
}

TEST_CASE("aero2 hardware clock: a stalled loop thread shows as an overrun and skipped samples",
          "[aero2][clock]") {
  // The sink stalls the loop thread 30 ms (15 periods) once, at tick 100.
  const ClockRun r = run_hardware_clock("1.0", 499, 100);
  INFO("ticks " << r.ticks << ", overruns " << r.overruns << ", skipped " << r.skipped << ", fault '"
                << r.fault << "'");
  CHECK(r.exit == rt::RunnerExit::duration);
  CHECK(r.overruns >= 1);
  // 15 periods late, the buffer (2) kept two: ≥ 13 overwritten and skipped; the tick index moved with them.
  CHECK(r.skipped >= 13);
  CHECK(r.ticks + r.skipped == 500);
  // The tick after the stall is as late as the stall, measured against the sample it waited for (as the
  // real clock measures a late wake-up against its deadline).
  CHECK(r.max_latency_us >= 25000.0);
  CHECK(r.last_k == 499);
}

TEST_CASE("aero2 hardware clock: rt.clock and aero2.clock_buffer_samples are checked with file, line and key",
          "[aero2][clock][config]") {
  auto error_for = [](const std::string& text) {
    try {
      (void)config::load_system_config_string(text, "/tmp/clock.yaml");
    } catch (const config::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  const std::string aero2 = "backend: aero2\naero2:\n  usb: {check: false}\n";
  CHECK(error_for(aero2 + "rt:\n  clock: hardware\n").empty());
  const auto cfg = config::load_system_config_string(aero2 + "rt:\n  clock: hardware\n", "/tmp/clock.yaml");
  CHECK(cfg.daemon.rt.clock == rt::LoopClock::hardware);
  CHECK(config::load_system_config_string(aero2, "/tmp/clock.yaml").daemon.rt.clock == rt::LoopClock::real);
  const std::string sim = error_for("backend: sim\nrt:\n  clock: hardware\n");
  CHECK_THAT(sim, Catch::Contains("/tmp/clock.yaml:3") && Catch::Contains("rt.clock") &&
                      Catch::Contains("hardware needs backend: aero2"));
  CHECK_THAT(error_for(aero2 + "rt:\n  clock: board\n"), Catch::Contains("rt.clock"));
  CHECK_THAT(error_for(aero2 + "  clock_buffer_samples: 0\n"),
             Catch::Contains("/tmp/clock.yaml:4") && Catch::Contains("aero2.clock_buffer_samples"));
}
