// Issue 10 item 2 on a physical backend: aero2d on the aero2 backend through the emulated libhil (the real
// backend code, the Quanser C API emulated over the simulated plant). A `select` into the paper PPO policy,
// which is not bumpless, is refused without "force": true and done with it; a bumpless one is not refused.
#include <catch2/catch.hpp>

#include "emulated_hil/hil_test_support.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::ControlClient;
using aero2::test::DaemonProcess;

TEST_CASE("on a physical backend a select that is not bumpless is refused unless forced",
          "[switching][aero2][daemon]") {
  aero2::test::TempDir dir;
  const auto socket = dir.path() / "ctl.sock";
  const auto cfg = dir.path() / "bench.yaml";
  std::string yaml = aero2::hil_test::bench_yaml("aero2");
  yaml += "controllers:\n  ppo:\n    policy: " AERO2_SOURCE_DIR "/policies/ppo_paper.safetensors\n";
  yaml += "telemetry: {enabled: false}\ncontrol_socket: {path: " + socket.string() + "}\n";
  yaml += "record: {directory: " + dir.path().string() + "}\n";
  yaml += "rt: {priority: 80, require: false}\ndaemon: {arm_at_start: false}\n";
  // The emulator reads the plant from the same file (AERO2_HIL_EMU_CONFIG).
  std::ofstream(cfg) << yaml;
  DaemonProcess d(
      dir, {yaml,
            {},
            false,
            {"AERO2_HIL_EMU_CONFIG=" + cfg.string(),
             "AERO2_HIL_EMU_LOG=" + (dir.path() / "calls.log").string(), "AERO2_HIL_EMU_LOG_READS=0"}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  const auto st = c.request(R"({"cmd":"status"})");
  INFO(st.dump());
  REQUIRE(st.at("backend").get<std::string>().find("aero2") != std::string::npos);
  // Not commissioned (this test is about select): arm with force.
  REQUIRE(c.request(R"({"cmd":"arm","force":true})").at("ok") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));

  auto r = c.request(R"({"cmd":"select","controller":"ppo"})");
  CHECK(r.at("ok") == false);
  CHECK(r.at("error").get<std::string>().find("not bumpless") != std::string::npos);
  CHECK(r.at("error").get<std::string>().find("force") != std::string::npos);
  CHECK(c.request(R"({"cmd":"status"})").at("controller") == "lqi");
  r = c.request(R"({"cmd":"select","controller":"ppo","force":"yes"})");
  CHECK(r.at("ok") == false);  // force is a boolean

  r = c.request(R"({"cmd":"select","controller":"mpc"})");  // bumpless: no force needed
  CHECK(r.at("ok") == true);
  CHECK(r.at("bumpless") == true);
  CHECK(r.at("applied") == true);
  r = c.request(R"({"cmd":"select","controller":"ppo","force":true})");
  CHECK(r.at("ok") == true);
  CHECK(r.at("bumpless") == false);
  CHECK(r.at("applied") == true);
  CHECK(c.request(R"({"cmd":"status"})").at("controller") == "ppo");
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 15.0, took) == 0);
}
