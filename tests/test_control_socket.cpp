// The control socket of the real aero2d: every malformed, oversized, deep, unknown or out-of-range request
// gets an error reply and changes nothing; valid commands act; many clients at once, a client that
// connects and hangs, one that sends half a line and one that never reads its replies do not stall others.
#include <catch2/catch.hpp>
#include <cstdio>

#include "aero2/base/json_depth.hpp"
#include "aero2/daemon/control_socket_server.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

TEST_CASE("request pre-checks: size and nesting depth and JSON object", "[control_socket]") {
  using aero2::base::json_nesting_depth;
  using aero2::daemon::parse_control_request;
  CHECK(json_nesting_depth(R"({"a":[1,{"b":2}]})") == 3);
  CHECK(json_nesting_depth(R"({"a":"[[[[{{{{"})") == 1);    // brackets inside strings do not count
  CHECK(json_nesting_depth(R"({"a":"\"[[[["})") == 1);      // nor after an escaped quote
  CHECK(json_nesting_depth(std::string(1000, '[')) == 33);  // stops counting past the limit
  nlohmann::json j;
  std::string error;
  CHECK(parse_control_request(R"({"cmd":"status"})", 4096, j, error));
  CHECK_FALSE(parse_control_request(std::string(5000, ' '), 4096, j, error));
  CHECK(error.find("exceeds 4096") != std::string::npos);
  CHECK_FALSE(parse_control_request(std::string(40, '[') + std::string(40, ']'), 4096, j, error));
  CHECK(error.find("deeper than 32") != std::string::npos);
  CHECK_FALSE(parse_control_request("{\"cmd\":", 4096, j, error));
  CHECK(error == "malformed JSON");
  CHECK_FALSE(parse_control_request("[1,2]", 4096, j, error));
  CHECK(error == "a request is a JSON object");
}

TEST_CASE("aero2d's control socket refuses bad requests without changing anything",
          "[control_socket][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port()), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  REQUIRE(c.request(R"({"cmd":"set_reference","deg":5})").value("ok", false));
  const auto before = c.request(R"({"cmd":"status"})");
  CHECK(before.at("reference_deg").get<double>() == Approx(5.0));
  CHECK((std::filesystem::status(socket).permissions() & std::filesystem::perms::all) ==
        (std::filesystem::perms::owner_read | std::filesystem::perms::owner_write |
         std::filesystem::perms::group_read | std::filesystem::perms::group_write));

  const std::vector<std::string> bad{
      "not json",
      R"({"cmd":)",
      "[1,2]",
      R"("status")",
      "{}",
      R"({"cmd":5})",
      R"({"cmd":"reboot"})",
      R"({"cmd":"status","verbose":true})",
      R"({"cmd":"set_reference"})",
      R"({"cmd":"set_reference","deg":"ten"})",
      R"({"cmd":"set_reference","deg":1000})",
      R"({"cmd":"set_reference","deg":-46})",
      R"({"cmd":"set_reference","deg":7,"extra":1})",
      R"({"cmd":"set_reference","deg":1e999})",
      R"({"cmd":"select","controller":"pid"})",
      R"({"cmd":"select"})",
      R"({"cmd":"run_profile","name":"nope"})",
      R"({"cmd":"record","file":"../../etc/passwd"})",
      R"({"cmd":"record","file":".hidden"})",
      R"({"cmd":"record","file":"ok.csv","format":"xml"})",
      std::string(R"({"cmd":"set_reference","deg":7,"x":)") + std::string(100, '[') + std::string(100, ']') +
          "}",
      std::string(R"({"cmd":"set_reference","deg":7,"pad":")") + std::string(10000, 'x') + "\"}",
  };
  for (const auto& req : bad) {
    INFO(req.substr(0, 120));
    const auto reply = c.request(req);
    CHECK(reply.at("ok") == false);
    CHECK(reply.at("error").is_string());
  }
  // A line far beyond the bound, sent in pieces: one error reply, the connection stays usable.
  c.send_raw(std::string(200000, 'y'));
  c.send_raw("\n");
  const auto big = nlohmann::json::parse(c.read_line());
  CHECK(big.at("ok") == false);
  CHECK(big.at("error").get<std::string>().find("exceeds") != std::string::npos);

  const auto after = c.request(R"({"cmd":"status","id":"after-bad"})");
  CHECK(after.at("id") == "after-bad");  // "id" is echoed
  CHECK(after.at("reference_deg").get<double>() == Approx(5.0));
  CHECK(after.at("controller") == before.at("controller"));
  CHECK(after.at("state") == "armed");
  CHECK(after.at("profile").is_null());
  CHECK(after.at("record").at("active") == false);

  // The valid commands act.
  const auto sel = c.request(R"({"cmd":"select","controller":"lqi"})");
  CHECK(sel.at("ok") == true);
  CHECK(sel.at("applied") == true);
  REQUIRE(c.request(R"({"cmd":"disarm"})").at("ok") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  auto s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("state") == "disarmed");
  CHECK(s.at("voltage").get<double>() == 0.0);
  REQUIRE(c.request(R"({"cmd":"arm"})").at("ok") == true);
  REQUIRE(c.request(R"({"cmd":"run_profile","name":"paper_80s"})").at("ok") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("state") == "armed");
  CHECK(s.at("profile").at("name") == "paper_80s");
  CHECK(s.at("reference_deg").get<double>() == Approx(0.0));  // the profile's first 10 s hold 0°
  const auto rec = c.request(R"({"cmd":"record","file":"cmd.csv"})");
  REQUIRE(rec.at("ok") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto rec_stop = c.request(R"({"cmd":"record_stop"})");
  CHECK(rec_stop.at("written").get<int>() > 50);
  CHECK(rec_stop.at("lost") == 0);
  CHECK(std::filesystem::exists(dir.path() / "cmd.csv"));

  // stop: exit 0.
  CHECK(c.request(R"({"cmd":"stop"})").at("ok") == true);
  CHECK(d.wait_exit(10.0) == 0);
  CHECK(d.final_status().at("exit").at("cause") == "stop command");
}

TEST_CASE("aero2d serves many clients while others hang or send half a line or never read",
          "[control_socket][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonYaml y;
  y.control_socket = ", idle_timeout_s: 1.5";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {}, false, {}});
  REQUIRE(d.wait_ready(socket));

  ControlClient hangs(socket);  // connects and never sends
  ControlClient half(socket);   // half a request, no newline
  half.send_raw(R"({"cmd":"sta)");
  ControlClient never_reads(socket);  // floods requests and never reads the replies
  std::string flood;
  for (int i = 0; i < 2000; ++i)
    flood += R"({"cmd":"status"})"
             "\n";
  never_reads.send_raw(flood);

  // Ten more clients at once, each asking concurrently: all answered promptly.
  std::vector<std::unique_ptr<ControlClient>> many;
  for (int i = 0; i < 10; ++i) many.push_back(std::make_unique<ControlClient>(socket));
  std::vector<std::thread> threads;
  std::atomic<int> ok{0};
  std::atomic<double> worst{0.0};
  const auto t0 = Clock::now();
  for (auto& cl : many) {
    threads.emplace_back([&, client = cl.get()] {
      for (int k = 0; k < 5; ++k) {
        const auto start = Clock::now();
        const auto r = client->request(R"({"cmd":"status"})", 10.0);
        const double dt = seconds_since(start);
        if (dt > worst.load()) worst.store(dt);
        if (r.value("ok", false)) ++ok;
      }
    });
  }
  for (auto& t : threads) t.join();
  std::printf("50 status requests from 10 clients: %.1f ms total, worst %.1f ms\n", seconds_since(t0) * 1e3,
              worst.load() * 1e3);
  CHECK(ok == 50);
  CHECK(worst.load() < 2.0);

  // The idle clients are dropped after the idle timeout (the hanging one gets a reason, then EOF).
  std::this_thread::sleep_for(std::chrono::milliseconds(2500));
  const std::string reason = hangs.read_line(2.0);
  CHECK(reason.find("idle timeout") != std::string::npos);
  CHECK(hangs.at_eof(2.0));
  CHECK(half.read_line(2.0).find("idle timeout") != std::string::npos);

  // And the daemon is fine: the loop ran all along.
  ControlClient c(socket);
  const auto s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("state") == "armed");
  CHECK(s.at("loop").at("ticks").get<double>() > 1000);
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
}
