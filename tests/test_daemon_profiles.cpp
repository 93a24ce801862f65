// aero2d's reference profiles from files (daemon.profile_dir; docs/daemon.md, docs/protocol.md): loaded and
// checked at start-up, before the loop runs; a socket client names a profile, never a path.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <thread>

#include "test_daemon_harness.hpp"

using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

namespace {

std::string with_profile_dir(const TempDir& dir, int port, const std::filesystem::path& profiles) {
  DaemonYaml opt;
  opt.extra = "daemon: {profile_dir: " + profiles.string() + "}\n";
  return daemon_yaml(dir, port, opt);
}

}  // namespace

TEST_CASE("aero2d plays a profile of daemon.profile_dir by name and refuses every path",
          "[control_socket][daemon][profile]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto profiles = dir.path() / "profiles";
  std::filesystem::create_directories(profiles);
  std::ofstream(profiles / "ramp_up.yaml") << "segments:\n  - {type: ramp, duration_s: 2, to_deg: 10}\n"
                                              "  - {type: hold, duration_s: 2}\n";
  std::ofstream(profiles / "README.md") << "beside the profiles: not one\n";
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {with_profile_dir(dir, rx.port(), profiles), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);

  // Paths, hidden names and what only looks like a name: an error reply each, nothing played.
  const std::vector<std::string> paths{
      "../ramp_up", "/etc/passwd", "profiles/ramp_up",   "..",      ".hidden",  "",
      "ramp_up/",   "a\\b",        std::string(65, 'x'), "ramp up", "~/ramp_up"};
  for (const auto& name : paths) {
    INFO(name);
    const auto reply = c.request(nlohmann::json{{"cmd", "run_profile"}, {"name", name}}.dump());
    CHECK(reply.at("ok") == false);
    CHECK(reply.at("error").get<std::string>().find("is not a profile name") != std::string::npos);
  }
  // A file's name with its extension is a valid name but no profile's.
  const auto ext = c.request(R"({"cmd":"run_profile","name":"ramp_up.yaml"})");
  CHECK(ext.at("ok") == false);
  CHECK(ext.at("error").get<std::string>().find("unknown profile 'ramp_up.yaml'") != std::string::npos);
  CHECK(c.request(R"({"cmd":"status"})").at("profile").is_null());

  // The file's profile by its name: played from the tick that applies it.
  const auto run = c.request(R"({"cmd":"run_profile","name":"ramp_up"})");
  REQUIRE(run.at("ok") == true);
  CHECK(run.at("duration_s").get<double>() == Approx(4.0));
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  const auto s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("profile").at("name") == "ramp_up");
  // About 1 s into a ramp of 5 °/s (the request and the sleep are not exact: 0.5 to 1.8 s).
  CHECK(s.at("reference_deg").get<double>() > 2.5);
  CHECK(s.at("reference_deg").get<double>() < 9.0);
  // The built-in profiles are still there.
  CHECK(c.request(R"({"cmd":"run_profile","name":"paper_80s"})").at("ok") == true);
  CHECK(c.request(R"({"cmd":"stop"})").at("ok") == true);
  CHECK(d.wait_exit(10.0) == 0);
}

TEST_CASE("aero2d refuses a bad profile folder or file at start-up, with file and line",
          "[daemon][profile]") {
  const std::filesystem::path data = std::filesystem::path(AERO2_SOURCE_DIR) / "tests/data/profiles";
  struct Case {
    const char* what;
    std::string file;      // copied into the folder ("" : the folder does not exist)
    std::string contents;  // written instead when not empty
    const char* message;
  };
  const Case cases[] = {
      {"missing folder", "", "", "daemon.profile_dir: not a folder"},
      {"malformed file", "csv_nan.csv", "", "csv_nan.csv:3: r_deg: expected a finite number"},
      {"beyond the socket's reference limit (45 deg)", "far.yaml",
       "segments:\n  - {type: step, duration_s: 5, to_deg: 50}\n", "control_socket.max_reference_deg"},
      {"a built-in profile's name", "paper_80s.csv", "t_s,r_deg\n0,0\n1,0\n", "is a built-in profile's name"},
  };
  for (const auto& c : cases) {
    INFO(c.what);
    TempDir dir;
    TelemetryReceiver rx;
    const auto profiles = dir.path() / "profiles";
    if (!c.file.empty()) {
      std::filesystem::create_directories(profiles);
      if (c.contents.empty()) {
        std::filesystem::copy_file(data / c.file, profiles / c.file);
      } else {
        std::ofstream(profiles / c.file) << c.contents;
      }
    }
    DaemonProcess d(dir, {with_profile_dir(dir, rx.port(), profiles), {}, false, {}});
    CHECK(d.wait_exit(30.0) == 2);
    CHECK(d.stderr_text().find(c.message) != std::string::npos);
    CHECK_FALSE(std::filesystem::exists(dir.path() / "ctl.sock"));
  }
}
