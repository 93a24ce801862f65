// Issue 10 item 4: requests the old parser accepted and must refuse — duplicate keys (the last one won:
// {"cmd":"disarm","cmd":"arm"} armed), a NUL byte (parsing stopped there and the rest of the line was
// dropped), a 4,096-byte request plus its newline (the documented limit includes the newline). Each is
// replayed against the real aero2d and must get a reply naming the problem and change nothing.
#include <catch2/catch.hpp>
#include <cstdio>

#include "aero2/daemon/control_socket_server.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

TEST_CASE("request pre-checks refuse duplicate keys, NUL bytes and a line over the limit with its newline",
          "[control_socket]") {
  using aero2::daemon::parse_control_request;
  nlohmann::json j;
  std::string error;
  CHECK_FALSE(parse_control_request(R"({"cmd":"disarm","cmd":"arm"})", 4096, j, error));
  CHECK(error == "duplicate key 'cmd'");
  CHECK_FALSE(parse_control_request(R"({"cmd":"set_reference","deg":1000,"deg":5})", 4096, j, error));
  CHECK(error == "duplicate key 'deg'");
  // Nested objects have keys of their own: the same key in two objects is fine, twice in one is not.
  CHECK(parse_control_request(R"({"cmd":"status","id":{"cmd":1}})", 4096, j, error));
  CHECK_FALSE(parse_control_request(R"({"cmd":"status","id":{"a":1,"a":2}})", 4096, j, error));
  CHECK(error == "duplicate key 'a'");
  const std::string nul =
      std::string(R"({"cmd":"select","controller":"lqi"})") + '\0' + R"({"cmd":"select","controller":"mpc"})";
  CHECK_FALSE(parse_control_request(nul, 4096, j, error));
  CHECK(error == "request contains a NUL byte at offset 35");
  // 4,095 bytes + newline = the limit: accepted; 4,096 + newline: refused.
  const auto padded = [](std::size_t size) {
    std::string s = R"({"cmd":"status","id":")";
    s += std::string(size - s.size() - 2, 'x');
    s += "\"}";
    return s;
  };
  REQUIRE(padded(4095).size() == 4095);
  CHECK(parse_control_request(padded(4095), 4096, j, error));
  CHECK_FALSE(parse_control_request(padded(4096), 4096, j, error));
  CHECK(error == "request exceeds 4096 bytes (newline included)");
}

TEST_CASE("aero2d refuses the review's duplicate-key, NUL and over-long requests and changes nothing",
          "[control_socket][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port()), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  REQUIRE(c.request(R"({"cmd":"disarm"})").at("ok") == true);
  REQUIRE(c.request(R"({"cmd":"set_reference","deg":3})").at("applied") == true);

  auto r = c.request(R"({"cmd":"disarm","cmd":"arm"})");
  CHECK(r.at("ok") == false);
  CHECK(r.at("error") == "duplicate key 'cmd'");
  r = c.request(R"({"cmd":"set_reference","deg":1000,"deg":5})");
  CHECK(r.at("ok") == false);
  CHECK(r.at("error") == "duplicate key 'deg'");
  r = c.request(std::string(R"({"cmd":"select","controller":"mpc"})") + '\0' +
                R"({"cmd":"select","controller":"lqi"})");
  CHECK(r.at("ok") == false);
  CHECK(r.at("error").get<std::string>().find("NUL byte") != std::string::npos);
  std::string big = R"({"cmd":"set_reference","deg":7,"id":")";
  big += std::string(4096 - big.size() - 2, 'x') + "\"}";
  REQUIRE(big.size() == 4096);
  r = c.request(big);
  CHECK(r.at("ok") == false);
  CHECK(r.at("error") == "request exceeds 4096 bytes (newline included)");

  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const auto s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("state") == "disarmed");  // not armed by the duplicate "cmd"
  CHECK(s.at("reference_deg").get<double>() == Approx(3.0));
  CHECK(s.at("controller") == "lqi");
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
}
