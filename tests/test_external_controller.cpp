// The external controller (controllers/src/external_controller.cpp): a Python PD controller through the
// Unix-socket protocol, in lockstep under the virtual clock (reproduces the same law written in C++) and
// under the real clock (deadline misses counted exactly, a dying process replaced by the fallback).
#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "aero2/controllers/external_controller.hpp"
#include "aero2/controllers/ppo_policy.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kKp = 200.0;  // ω_n ≈ 3.8 rad/s, ζ ≈ 0.54 on the nominal model
constexpr double kKd = 60.0;

std::filesystem::path temp_folder() {
  char tmpl[] = "/tmp/aero2-ext-XXXXXX";
  const char* dir = ::mkdtemp(tmpl);
  REQUIRE(dir != nullptr);
  return dir;
}

// configs/sim.yaml's plant and loop with an external PD controller started by the controller itself.
config::SystemConfig external_config(const std::filesystem::path& dir, const std::string& extra_args,
                                     double period_ms, const std::string& on_miss = "lqi") {
  const std::string yaml =
      "plant: {encoder_counts_per_rev: 2048, imbalance: 0.1}\n"
      "controllers:\n"
      "  external:\n"
      "    socket: " +
      (dir / "ext.sock").string() + "\n    period_ms: " + std::to_string(period_ms) +
      "\n    deadline_fraction: 0.5\n    on_miss: " + on_miss +
      "\n    command: [python3, " AERO2_SOURCE_DIR "/examples/external/pd.py, --kp, '" + std::to_string(kKp) +
      "', --kd, '" + std::to_string(kKd) + "'" + extra_args + "]\n";
  return config::load_system_config_string(yaml, dir / "external.yaml");
}

// The same PD law as examples/external/pd.py, in C++, with the external controller's timing (its output is
// applied from the tick after the update) and the same rate estimate (an LQI observer at the base tick that
// tracks the applied voltage, as ExternalController's fallback does).
class CppPd final : public ctl::Controller {
 public:
  explicit CppPd(const ctl::ExternalParams& p) : p_(p), estimator_(p.fallback) {}
  std::string_view name() const noexcept override { return "cpp_pd"; }
  double period_s() const noexcept override { return p_.period_s; }
  void reset(const ctl::ControlInput& in) noexcept override {
    estimator_.reset(in);
    held_ = in.applied_voltage;
    pending_ = false;
  }
  ctl::ControlOutput update(const ctl::ControlInput& in) noexcept override {
    if (pending_) apply();
    follow(in);
    const double u0 = p_.fallback.model.gravity / p_.fallback.model.input_gain * std::sin(in.reference_rad);
    next_ = u0 - kKp * (in.pitch_rad - in.reference_rad) - kKd * estimator_.estimated_rate();
    next_ = std::clamp(next_, -p_.voltage_limit, p_.voltage_limit);
    pending_ = true;
    return {held_, ctl::UpdateStatus::ok};
  }
  bool poll(const ctl::ControlInput& in, ctl::ControlOutput& out) noexcept override {
    const bool changed = pending_;
    if (pending_) apply();
    follow(in);
    out = {held_, ctl::UpdateStatus::ok};
    return changed;
  }

 private:
  void apply() {
    held_ = next_;
    pending_ = false;
  }
  void follow(const ctl::ControlInput& in) {
    ctl::ControlInput t = in;
    t.command_voltage = std::clamp(held_, -p_.voltage_limit, p_.voltage_limit);
    estimator_.track(t);
  }
  ctl::ExternalParams p_;
  ctl::LqiController estimator_;
  double held_ = 0.0, next_ = 0.0;
  bool pending_ = false;
};

struct LoopBench {
  LoopBench(const config::SystemConfig& c, std::unique_ptr<ctl::Controller> ctrl) : config(c) {
    controller = std::move(ctrl);
    ptrs.push_back(controller.get());
    backend = config::make_sim_backend(config);
    backend->configure();
    backend->activate();
    loop = std::make_unique<rt::ControlLoop>(config.loop, *backend, ptrs, 0);
  }
  config::SystemConfig config;
  std::unique_ptr<ctl::Controller> controller;
  std::vector<ctl::Controller*> ptrs;
  std::unique_ptr<hal::Backend> backend;
  std::unique_ptr<rt::ControlLoop> loop;
};

double reference_at(std::uint64_t tick) {
  const double t = static_cast<double>(tick) * 0.002;
  return (t < 1.0 ? 0.0 : t < 4.0 ? 15.0 : -10.0) * kDeg;
}

}  // namespace

TEST_CASE("external controller in lockstep: a Python PD reproduces the same PD in C++", "[external]") {
  const auto dir = temp_folder();
  const auto config = external_config(dir, "", 10.0);
  REQUIRE(config.optional_section<ctl::ExternalParams>("external") != nullptr);
  auto ext = config::make_controller(config, "external");
  ext->prepare(ctl::ExecutionMode::virtual_clock);
  auto* ext_raw = dynamic_cast<ctl::ExternalController*>(ext.get());
  REQUIRE(ext_raw != nullptr);
  LoopBench python(config, std::move(ext));
  LoopBench cpp(config, std::make_unique<CppPd>(config.section<ctl::ExternalParams>("external")));
  python.loop->request_arm(true);
  cpp.loop->request_arm(true);
  double worst = 0.0;
  double peak_error = 0.0;
  const std::uint64_t ticks = 3500;  // 7 s: two set-point changes
  for (std::uint64_t k = 0; k < ticks; ++k) {
    python.loop->tick(k, reference_at(k));
    cpp.loop->tick(k, reference_at(k));
    worst = std::max(worst, std::abs(python.loop->last().voltage - cpp.loop->last().voltage));
    if (k > ticks - 250)
      peak_error = std::max(peak_error, std::abs(python.loop->last().pitch_rad / kDeg + 10.0));
  }
  INFO("largest |u_python − u_cpp| = " << worst << " V");
  CHECK(worst <= 1e-6);
  CHECK(python.controller->fallback_count() == 0);
  const auto c = ext_raw->counters();
  CHECK(c.requests == ticks / 5);
  CHECK(c.replies == c.requests);
  CHECK(c.misses == 0);
  // A PD has a steady-state error against the imbalance (0.1 / (200 · 0.0682) rad ≈ 0.42°).
  CHECK(peak_error < 1.0);
  std::filesystem::remove_all(dir);
}

namespace {

struct RealClockRun {
  std::uint64_t misses = 0, overruns = 0, ticks = 0, fallback_ticks = 0, updates = 0, stalls = 0;
  double control_p99_us = 0.0;
  std::string condition;
  double final_error_deg = 0.0;
  ctl::ExternalController::Counters counters;
};

class CountingSink final : public rt::TickSink {
 public:
  void on_tick(const rt::TickRecord& r) noexcept override {
    if (r.sample.update_status == ctl::UpdateStatus::fallback) ++fallback_ticks;
    if (r.sample.controller_ran) ++updates;
    // A host stall (this VM has 10–100 ms ones) delays the controller process with everything else.
    if (r.wakeup_latency_us > 25000.0F) ++stalls;
  }
  std::uint64_t stalls = 0;
  std::uint64_t fallback_ticks = 0;
  std::uint64_t updates = 0;
};

RealClockRun run_real_clock(const std::string& extra_args, double seconds, double period_ms) {
  const auto dir = temp_folder();
  const auto config = external_config(dir, extra_args, period_ms);
  auto ext = config::make_controller(config, "external");
  ext->prepare(ctl::ExecutionMode::real_time);
  auto* raw = dynamic_cast<ctl::ExternalController*>(ext.get());
  // The process connects before the run starts (in aero2d it may come later: the fallback runs meanwhile).
  for (int i = 0; i < 500 && raw->counters().connects == 0; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  REQUIRE(raw->counters().connects == 1);
  LoopBench b(config, std::move(ext));
  rt::ReferencePlayer reference({}, config.loop.base_period_s, 10 * kDeg);
  CountingSink sink;
  rt::TickSink* sinks[] = {&sink};
  rt::RealtimeParams params;
  params.priority = 80;  // SCHED_FIFO where permitted (root, CI); otherwise degraded to SCHED_OTHER
  params.lock_memory = false;
  params.hold_dma_latency = false;
  const auto stop_tick = static_cast<std::uint64_t>(seconds / 0.002) - 1;
  rt::RealtimeRunner runner(*b.loop, reference, params, sinks, stop_tick);
  b.loop->request_arm(true);
  runner.start();
  (void)runner.join();
  RealClockRun out;
  out.misses = b.controller->fallback_count();
  out.overruns = runner.stats().overruns.load();
  out.ticks = runner.stats().ticks.load();
  out.fallback_ticks = sink.fallback_ticks;
  out.updates = sink.updates;
  out.stalls = sink.stalls;
  out.control_p99_us = runner.stats().control.summary().p99_us;
  out.condition = std::string(b.controller->condition());
  out.final_error_deg = b.loop->last().pitch_rad / kDeg - 10.0;
  out.counters = raw->counters();
  std::filesystem::remove_all(dir);
  return out;
}

}  // namespace

TEST_CASE("external controller, real clock: a process late every 10th period gives exactly those fallbacks",
          "[external][realtime]") {
  // 100-ms period, deadline 50 ms; the process sleeps 75 ms before every 10th reply: that reply misses its
  // deadline, the next state (sent 100 ms after) is answered in time. 6 s = 60 periods → 6 misses. The
  // 50-ms margins on both sides absorb this VM's host stalls (10–100 ms, rarely above 50).
  const auto r = run_real_clock(", --sleep-every, '10', --sleep-s, '0.075'", 6.0, 100.0);
  INFO("misses " << r.misses << ", stalls " << r.stalls << ", late " << r.counters.late << ", requests "
                 << r.counters.requests << ", overruns " << r.overruns << " of " << r.ticks
                 << " ticks, control p99 " << r.control_p99_us << " µs");
  CHECK(r.counters.requests >= 59);
  CHECK(r.counters.requests == r.updates);
  // Exactly the injected misses — one more per host stall of the loop longer than the 25-ms margin (the
  // stall delays the process as well; counted from the loop's own wake-up latencies, 0 on an idle machine).
  const std::uint64_t injected = r.counters.requests / 10;
  CHECK(r.misses >= injected);
  CHECK(r.misses <= injected + r.stalls);
  CHECK(r.counters.late >= injected);   // each injected reply did arrive, after its deadline
  CHECK(r.fallback_ticks == r.misses);  // one fallback tick per miss (then the LQI holds, counted once)
  // The RT side never waits on the socket: its update costs what an LQI step does.
  CHECK(r.control_p99_us < 200.0);
  CHECK(std::abs(r.final_error_deg) < 3.0);
}

TEST_CASE("external controller, real clock: a process that dies is named and replaced by the fallback",
          "[external][realtime]") {
  // The process exits after 40 replies (0.4 s at 10 ms); the LQI fallback takes over at the next deadline
  // and holds the beam at the reference until the end of the run.
  const auto r = run_real_clock(", --exit-after, '40'", 3.0, 10.0);
  INFO("condition '" << r.condition << "', misses " << r.misses << ", requests " << r.counters.requests);
  CHECK(r.condition.find("disconnected") != std::string::npos);
  // It answered 40 states (those that came late under load were discarded as late), then exited.
  CHECK(r.counters.replies + r.counters.late >= 39);
  CHECK(r.counters.replies + r.counters.late <= 41);
  // Every period after the death is a miss (counted once each; the last update's deadline may fall after
  // the stop tick), and the LQI brought the beam to 10°.
  CHECK(r.misses + r.counters.replies >= r.updates - 1);
  CHECK(r.misses + r.counters.replies <= r.updates);
  CHECK(std::abs(r.final_error_deg) < 1.0);
}

namespace {

// A scripted controller process in this test: connects, reads every state line and answers it as `mode`
// says — never, late (after the deadline), or with a seq that was never sent.
enum class PeerMode { never_replies, late, wrong_ids };

class ScriptedPeer {
 public:
  ScriptedPeer(const std::filesystem::path& path, PeerMode mode) : mode_(mode) {
    for (int i = 0; i < 500 && fd_ < 0; ++i) {
      const int fd = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
      sockaddr_un addr{};
      addr.sun_family = AF_UNIX;
      std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", path.c_str());
      if (::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) {
        fd_ = fd;
      } else {
        ::close(fd);
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
    }
    REQUIRE(fd_ >= 0);
    thread_ = std::thread([this] { run(); });
  }
  ~ScriptedPeer() {
    stop_ = true;
    thread_.join();
    ::close(fd_);
  }

 private:
  void run() {
    std::string rx;
    char buf[4096];
    while (!stop_) {
      pollfd p{fd_, POLLIN, 0};
      if (::poll(&p, 1, 20) <= 0) continue;
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0) return;
      rx.append(buf, static_cast<std::size_t>(n));
      for (auto nl = rx.find('\n'); nl != std::string::npos; nl = rx.find('\n')) {
        const auto j = nlohmann::json::parse(rx.substr(0, nl), nullptr, false);
        rx.erase(0, nl + 1);
        if (!j.is_object() || !j.contains("seq")) continue;  // the hello
        const auto seq = j["seq"].get<std::uint64_t>();
        if (mode_ == PeerMode::never_replies) continue;
        if (mode_ == PeerMode::late) std::this_thread::sleep_for(std::chrono::milliseconds(8));
        const std::uint64_t answered = mode_ == PeerMode::wrong_ids ? seq + 1000 : seq;
        const std::string line = "{\"seq\":" + std::to_string(answered) + ",\"u\":1.0}\n";
        (void)::send(fd_, line.data(), line.size(), MSG_NOSIGNAL);
      }
    }
  }
  PeerMode mode_;
  int fd_ = -1;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// Drives the controller's real-clock side by hand for `updates` periods of 10 ms (deadline 6 ms) and
// returns what status would show.
std::string condition_after(PeerMode mode, int updates,
                            ctl::ExternalController::Counters* counters = nullptr) {
  const auto dir = temp_folder();
  const std::string yaml = "controllers:\n  external: {socket: " + (dir / "ext.sock").string() +
                           ", period_ms: 10, deadline_fraction: 0.5}\n";
  const auto config = config::load_system_config_string(yaml, dir / "x.yaml");
  auto ext = config::make_controller(config, "external");
  ext->prepare(ctl::ExecutionMode::real_time);
  std::string condition;
  {
    ScriptedPeer peer(dir / "ext.sock", mode);
    ctl::ControlInput in;
    ext->reset(in);
    for (int k = 0; k < updates; ++k) {
      in.time_s = 0.01 * k;
      in.command_voltage = std::numeric_limits<double>::quiet_NaN();
      (void)ext->update(in);
      for (int t = 1; t < 5; ++t) {
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        ctl::ControlInput p = in;
        p.time_s = in.time_s + 0.002 * t;
        ctl::ControlOutput out;
        (void)ext->poll(p, out);
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));  // the last reply, late ones included
    condition = ext->condition();
  }
  if (counters != nullptr) *counters = dynamic_cast<ctl::ExternalController&>(*ext).counters();
  std::filesystem::remove_all(dir);
  return condition;
}

// The number before `what` in a condition text ("(50 states sent: 50 never answered, ...").
long count_in(const std::string& text, const std::string& what) {
  const auto at = text.find(" " + what);
  if (at == std::string::npos) return -1;
  auto start = at;
  while (start > 0 && std::isdigit(static_cast<unsigned char>(text[start - 1])) != 0) --start;
  return start == at ? -1 : std::stol(text.substr(start, at - start));
}

}  // namespace

TEST_CASE("external controller: status names a process that never replies, replies late or with wrong ids",
          "[external][realtime]") {
  // Issue 30 case 9: before, such a process showed only as fallback counts; conditions stayed {}.
  constexpr int kUpdates = 40;
  const std::string never = condition_after(PeerMode::never_replies, kUpdates);
  INFO("never replies: '" << never << "'");
  CHECK_THAT(never, Catch::Contains("never replies"));
  // Every state sent (the worker may miss one in a host stall of over a period), none answered (the last
  // one's deadline may still be pending).
  const long sent = count_in(never, "states sent:");
  CHECK(sent >= kUpdates - 2);
  CHECK(sent <= kUpdates);
  CHECK(count_in(never, "never answered,") >= sent - 1);

  const std::string late = condition_after(PeerMode::late, kUpdates);
  INFO("late: '" << late << "'");
  CHECK_THAT(late, Catch::Contains("replies late"));
  // 8 ms for a 6-ms deadline, within the 10-ms period: every reply is late, none is missing.
  CHECK(count_in(late, "late,") >= count_in(late, "states sent:") - 1);
  CHECK(count_in(late, "never answered,") <= 1);

  const std::string wrong = condition_after(PeerMode::wrong_ids, kUpdates);
  INFO("wrong ids: '" << wrong << "'");
  CHECK_THAT(wrong, Catch::Contains("wrong ids"));
  CHECK(count_in(wrong, "wrong ids,") >= count_in(wrong, "states sent:") - 1);
  CHECK(count_in(wrong, "states sent:") >= kUpdates - 2);
}

TEST_CASE("controllers.external: bad keys name file, line and key", "[external][config]") {
  const auto dir = temp_folder();
  CHECK_THROWS_WITH(config::load_system_config_string(
                        "controllers:\n  external: {socket: s.sock, deadline_fraction: 2}\n", dir / "x.yaml"),
                    Catch::Contains("x.yaml:2") && Catch::Contains("deadline_fraction"));
  CHECK_THROWS_WITH(config::load_system_config_string(
                        "controllers:\n  external: {socket: s.sock, period_ms: 3}\n", dir / "x.yaml"),
                    Catch::Contains("period_ms") && Catch::Contains("multiple"));
  CHECK_THROWS_WITH(config::load_system_config_string("controller: external\n", dir / "x.yaml"),
                    Catch::Contains("controllers.external"));
  std::filesystem::remove_all(dir);
}

TEST_CASE("examples/external/sb3_policy.py: an SB3 zip run with PyTorch gives the converted policy's actions",
          "[external][sb3]") {
  // The example evaluates the zip's actor with torch (float32); the same zip converted by
  // scripts/aero2-import-sb3 and loaded by the C++ PPO runtime (double) must give the same action for every
  // observation the example saw in a 2-s lockstep run (1e-5, the converter's own tolerance against torch).
  if (std::system("/usr/bin/python3 -c 'import torch' 2>/dev/null") != 0) {
    FAIL("PyTorch is not importable by /usr/bin/python3 (scripts/install-deps.sh installs python3-torch)");
  }
  const auto dir = temp_folder();
  const std::string zip = AERO2_SOURCE_DIR "/tests/data/sb3/tanh_64_64.zip";
  const auto log = dir / "actions.jsonl";
  const std::string yaml = "controllers:\n  external:\n    socket: " + (dir / "ext.sock").string() +
                           "\n    period_ms: 100\n    command: [/usr/bin/python3, " AERO2_SOURCE_DIR
                           "/examples/external/sb3_policy.py, --zip, " +
                           zip + ", --log, " + log.string() + "]\n";
  const auto config = config::load_system_config_string(yaml, dir / "sb3.yaml");
  {
    auto ext = config::make_controller(config, "external");
    ext->prepare(ctl::ExecutionMode::virtual_clock);
    LoopBench b(config, std::move(ext));
    b.loop->request_arm(true);
    for (std::uint64_t k = 0; k < 1000; ++k) b.loop->tick(k, 5.0 * kDeg);
    CHECK(b.controller->fallback_count() == 0);
  }  // the process is stopped here: its log is complete
  const auto converted = dir / "tanh_64_64.safetensors";
  const std::string cmd = "/usr/bin/python3 " AERO2_SOURCE_DIR "/scripts/aero2-import-sb3 " + zip + " " +
                          converted.string() + " > /dev/null";
  REQUIRE(std::system(cmd.c_str()) == 0);
  const auto policy = ctl::PpoPolicy::load(converted);
  std::vector<double> workspace(policy.workspace_size());
  std::ifstream in(log);
  std::string line;
  std::size_t lines = 0;
  double worst = 0.0;
  while (std::getline(in, line)) {
    const auto j = nlohmann::json::parse(line);
    const std::vector<double> obs = j["obs"].get<std::vector<double>>();
    REQUIRE(obs.size() == policy.observation_size());
    const double cpp = std::clamp(policy.mean_action(obs, workspace), -1.0, 1.0);
    worst = std::max(worst, std::abs(cpp - j["action"].get<double>()));
    ++lines;
  }
  INFO("largest |action_torch − action_c++| = " << worst << " over " << lines << " periods");
  CHECK(lines == 20);
  CHECK(worst <= 1e-5);
  std::filesystem::remove_all(dir);
}
