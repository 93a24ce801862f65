// The worked example's own test (compiled into aero2_tests by tests/CMakeLists.txt, as every controller
// folder's test_*.cpp): the PID of this folder, registered by its one line in controllers/CMakeLists.txt,
// is configured by its section, runs the paper's step test through aero2-eval's path, and appears in
// `aero2-eval --list`, `aero2-eval --controller pid` and aero2d's `status` and `select`. The docs table and
// the strict parser are checked with every controller's (tests/test_controller_plugins.cpp).
#include <sys/wait.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <string>
#include <thread>

#include "aero2/eval/evaluation.hpp"
#include "aero2/system/system_config.hpp"
#include "pid_controller.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;
using namespace aero2::test;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

struct Ran {
  std::string out;
  int status = -1;
};

Ran run_command(const std::string& command) {
  Ran r;
  std::FILE* p = ::popen(command.c_str(), "r");
  REQUIRE(p != nullptr);
  char buf[4096];
  std::size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int status = ::pclose(p);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

// configs/sim.yaml with `pid: {}` under controllers: (every key at its default), written beside it so that
// its relative paths resolve.
std::filesystem::path sim_with_pid(const std::filesystem::path& dir) {
  std::string text = read_text(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const std::string key = "\ncontrollers:\n";
  const auto at = text.find(key);
  REQUIRE(at != std::string::npos);
  text.insert(at + key.size(), "  pid: {}\n");
  const auto file = dir / "sim-pid.yaml";
  std::ofstream(file) << text;
  return file;
}

}  // namespace

TEST_CASE("pid: configured by its section, the paper's step test ends on target", "[controllers][pid]") {
  const auto plain = config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  CHECK_FALSE(config::controller_configured(plain, "pid"));  // the paper's set stays the paper's
  CHECK_THROWS_WITH(config::load_system_config_string("controller: pid\n", "pid.yaml"),
                    Catch::Contains("controller: pid needs a controllers.pid section"));

  const auto config = config::load_system_config_string("controller: pid\ncontrollers:\n  pid: {}\n",
                                                        AERO2_SOURCE_DIR "/configs/pid.yaml");
  CHECK(config.controller == "pid");
  CHECK(config.section<ctl::PidParams>("pid").voltage_limit == config.loop.voltage_limit);  // the loop's fact
  CHECK_THROWS_WITH(config::load_system_config_string("controllers:\n  pid: {pole_rad_s: 0.1}\n", "pid.yaml"),
                    Catch::Contains("controllers.pid.pole_rad_s: too slow for the model"));

  // The paper's step test (10 s at 0°, then 60 s at the target) on the simulated plant of sim.yaml: the
  // triple pole at −1.5 rad/s settles in ~5 s; 60 s after the step the integrator has removed the error down
  // to the encoder's resolution (0.18°), and the anti-windup bounds the overshoot of the saturated 40° step.
  TempDir dir;
  const auto sim = config::load_system_config(sim_with_pid(dir.path()));
  for (const double target : {10.0, -20.0, 40.0}) {
    INFO("step to " << target << " deg");
    const auto run = eval::run_protocol_segment(sim, "pid", rt::ReferenceProfile::step(target * kDeg));
    REQUIRE_FALSE(run.faulted);
    REQUIRE(run.samples.size() > 30000);
    CHECK(std::abs(run.samples.back().pitch_rad / kDeg - target) <= 0.2);
    double peak = 0.0;
    for (const auto& s : run.samples) peak = std::max(peak, std::abs(s.pitch_rad / kDeg));
    CHECK(peak <= std::abs(target) * 1.3);
  }
}

TEST_CASE("pid: aero2-eval lists it and runs it by name", "[controllers][pid][eval]") {
  TempDir dir;
  const auto file = sim_with_pid(dir.path());
  const std::string eval = std::string(AERO2_BIN_DIR) + "/aero2-eval --config " + file.string();
  const auto plain = run_command(std::string(AERO2_BIN_DIR) + "/aero2-eval --config " AERO2_SOURCE_DIR
                                                              "/configs/sim.yaml --list");
  REQUIRE(plain.status == 0);
  CHECK_THAT(plain.out, Catch::Contains("pid        not configured"));
  const auto listed = run_command(eval + " --list");
  REQUIRE(listed.status == 0);
  CHECK_THAT(listed.out, Catch::Contains("pid        configured"));
  const auto ran = run_command(eval + " --controller pid --no-figures --quiet --out " +
                               (dir.path() / "out").string() + " 2>&1");
  INFO(ran.out);
  REQUIRE(ran.status == 0);
  CHECK_THAT(read_text(dir.path() / "out" / "summary.json"), Catch::Contains("\"pid\""));
}

TEST_CASE("pid: aero2d lists it in status and selects it", "[controllers][pid][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonYaml y;
  y.extra = "controllers:\n  pid: {}\ndaemon: {start_reference_deg: 10}\n";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  const auto names = c.request(R"({"cmd":"status"})").at("controllers");
  CHECK(std::find(names.begin(), names.end(), "pid") != names.end());
  CHECK(c.request(R"({"cmd":"select","controller":"pid"})").at("applied") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the loop takes the switch at its next tick
  CHECK(c.request(R"({"cmd":"status"})").at("controller") == "pid");
  double took = 0.0;
  REQUIRE(d.terminate(SIGTERM, 10.0, took) == 0);
}
