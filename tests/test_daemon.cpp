// aero2d as a process on the simulated plant in real time: telemetry, reference tracking, a clean stop on
// SIGTERM with 0 V as the last command, receivers that never read, and the real-time set-up's reporting.
// Each case runs the daemon for a few seconds (the machine is shared: tolerances are generous).
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>

#include "aero2/daemon/sample_recorder.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonOptions;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

namespace {

std::vector<std::string> split(const std::string& line, char sep) {
  std::vector<std::string> out;
  std::stringstream s(line);
  std::string field;
  while (std::getline(s, field, sep)) out.push_back(field);
  return out;
}

}  // namespace

TEST_CASE("aero2d follows a reference change and streams telemetry and stops cleanly on SIGTERM",
          "[daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonYaml y;
  y.record = ", path: " + (dir.path() / "run.csv").string() + ", format: csv";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);

  // Telemetry arrives and parses: PlotJuggler's layout with the required fields.
  const auto t0 = Clock::now();
  while (rx.count() < 100 && seconds_since(t0) < 10.0)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  {
    const auto grams = rx.datagrams();
    REQUIRE(grams.size() >= 100);
    const auto& g = grams.back();
    REQUIRE(g.at("timestamp").is_number());
    const auto& a = g.at("aero2");
    for (const char* key : {"pitch_deg", "reference_deg", "voltage", "seq"}) CHECK(a.at(key).is_number());
    CHECK(a.at("controller") == "lqi");
    CHECK(a.at("loop").at("wakeup_latency_us").is_number());
    CHECK(rx.parse_errors() == 0);
  }

  // aero2ctl's path: set_reference 10 → the simulated pitch within ±0.5° of 10° (acceptance: 5 s).
  const auto reply = c.request(R"({"cmd":"set_reference","deg":10})");
  REQUIRE(reply.value("ok", false));
  const auto t_ref = Clock::now();
  double reached_after = -1.0;
  double pitch = 0.0;
  while (seconds_since(t_ref) < 10.0) {
    const auto s = c.request(R"({"cmd":"status"})");
    pitch = s.at("pitch_deg").get<double>();
    if (std::abs(pitch - 10.0) <= 0.5 && s.at("reference_deg").get<double>() == Approx(10.0)) {
      reached_after = seconds_since(t_ref);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  std::printf("set_reference 10: within 0.5 deg after %.2f s (pitch %.3f)\n", reached_after, pitch);
  REQUIRE(reached_after >= 0.0);
  CHECK(reached_after < 8.0);  // 5 s is the acceptance on a quiet machine; CI is shared
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto settled = c.request(R"({"cmd":"status"})");
  CHECK(settled.at("pitch_deg").get<double>() == Approx(10.0).margin(0.5));
  CHECK(settled.at("voltage").get<double>() > 0.5);  // holding 10° takes ≈ 2.1 V
  CHECK(settled.at("state") == "armed");

  // SIGTERM: exit 0, the loop's last command 0 V, amplifiers off.
  double took = 0.0;
  const int code = d.terminate(SIGTERM, 10.0, took);
  std::printf("SIGTERM → exit in %.1f ms\n", took * 1e3);
  REQUIRE(code == 0);
  CHECK(took < 2.0);  // acceptance 100 ms, measured by the benchmark; here a loaded CI machine is allowed
  const auto final_status = d.final_status();
  REQUIRE(final_status.is_object());
  CHECK(final_status.at("exit").at("last_loop_command_v").get<double>() == 0.0);
  CHECK(final_status.at("exit").at("amplifiers") == false);
  CHECK(final_status.at("exit").at("cause") == "SIGTERM");
  CHECK(d.stderr_text().find("last loop command 0.000 V, amplifiers off") != std::string::npos);

  // The recording: every executed tick, consecutive, the last one the stop tick with 0 V.
  std::ifstream csv(dir.path() / "run.csv");
  std::string line;
  std::getline(csv, line);
  const auto header = split(line, ',');
  REQUIRE(header.at(0) == "seq");
  const auto col = [&](const char* name) {
    return static_cast<std::size_t>(std::find(header.begin(), header.end(), name) - header.begin());
  };
  std::size_t rows = 0;
  std::vector<std::string> last;
  bool consecutive = true;
  while (std::getline(csv, line)) {
    last = split(line, ',');
    consecutive = consecutive && std::stoull(last.at(0)) == rows;
    ++rows;
  }
  CHECK(consecutive);
  CHECK(rows == final_status.at("loop").at("ticks").get<std::size_t>());
  CHECK(final_status.at("record").at("lost") == 0);
  REQUIRE(rows > 500);
  CHECK(std::stod(last.at(col("voltage_v"))) == 0.0);
  CHECK(last.at(col("state")) == "disarmed");
  CHECK(last.at(col("final")) == "1");

  // The last telemetry datagram is the closing one: final, 0 V, amplifiers off.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const auto grams = rx.datagrams();
  REQUIRE(!grams.empty());
  const auto& closing = grams.back().at("aero2");
  CHECK(closing.at("final") == 1);
  CHECK(closing.at("amplifiers") == 0);
  CHECK(closing.at("voltage").get<double>() == 0.0);
  // Loopback with a reading receiver: no seq gaps.
  std::uint64_t missing = 0;
  for (std::size_t i = 1; i < grams.size(); ++i) {
    const auto a = grams[i - 1].at("aero2").at("seq").get<std::uint64_t>();
    const auto b = grams[i].at("aero2").at("seq").get<std::uint64_t>();
    if (b > a + 1) missing += b - a - 1;
  }
  CHECK(missing == 0);
}

TEST_CASE("aero2d stops at --duration with N samples recorded and exits 0", "[daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  DaemonYaml y;
  y.record = ", path: " + (dir.path() / "run.bin").string() + ", format: binary";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {"--duration", "1.5"}, false, {}});
  const int code = d.wait_exit(60.0);
  INFO(d.stderr_text());
  REQUIRE(code == 0);
  const auto rec = aero2::daemon::read_binary_recording(dir.path() / "run.bin");
  const auto st = d.final_status();
  const auto skipped = st.at("loop").at("skipped_periods").get<std::uint64_t>();
  // 1.5 s = 750 periods: every executed tick recorded, and executed + skipped = 750.
  REQUIRE(!rec.records.empty());
  CHECK(rec.records.size() + skipped == 750);
  CHECK(rec.records.back().tick >= 749);
  CHECK(rec.records.back().voltage == 0.0);
  CHECK((rec.records.back().flags & 2U) != 0);  // final
  for (std::size_t i = 0; i < rec.records.size(); ++i) REQUIRE(rec.records[i].seq == i);
  CHECK(st.at("exit").at("cause") == "duration reached");
}

TEST_CASE("aero2d keeps running when the telemetry receiver never reads or is absent", "[daemon]") {
  TempDir dir;
  TelemetryReceiver never_reads(/*reading=*/false, /*rcvbuf=*/4096);
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {daemon_yaml(dir, never_reads.port()), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  const auto s0 = c.request(R"({"cmd":"status"})");
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const auto s1 = c.request(R"({"cmd":"status"})");
  const double elapsed = s1.at("time_s").get<double>() - s0.at("time_s").get<double>();
  const auto ticks = s1.at("loop").at("ticks").get<double>() - s0.at("loop").at("ticks").get<double>();
  std::printf("receiver never reads: %.0f ticks in %.2f s loop time, telemetry sent %llu, queue drops %llu\n",
              ticks, elapsed, s1.at("telemetry").at("sent").get<unsigned long long>(),
              s1.at("telemetry").at("queue_drops").get<unsigned long long>());
  CHECK(elapsed > 1.5);                  // the loop clock advanced in real time
  CHECK(ticks > 0.5 * elapsed / 0.002);  // and the loop ran (skips under load are allowed)
  CHECK(s1.at("state") == "armed");
  CHECK(s1.at("fault").is_null());
  // The sender is never blocked by the receiver: the kernel drops at the receiver, the queue stays empty.
  CHECK(s1.at("telemetry").at("queue_drops") == 0);
  CHECK(s1.at("telemetry").at("sent").get<double>() > s0.at("telemetry").at("sent").get<double>());

  // Now to a port nobody listens on (ICMP port unreachable): still no effect on the loop.
  double took = 0.0;
  REQUIRE(d.terminate(SIGTERM, 10.0, took) == 0);
  TempDir dir2;
  int absent_port = 0;
  {
    TelemetryReceiver probe(false);
    absent_port = probe.port();
  }  // closed: nothing listens there now
  DaemonProcess d2(dir2, {daemon_yaml(dir2, absent_port), {}, false, {}});
  REQUIRE(d2.wait_ready(dir2.path() / "ctl.sock"));
  std::this_thread::sleep_for(std::chrono::seconds(1));
  ControlClient c2(dir2.path() / "ctl.sock");
  const auto s2 = c2.request(R"({"cmd":"status"})");
  CHECK(s2.at("state") == "armed");
  CHECK(s2.at("telemetry").at("queue_drops") == 0);
  REQUIRE(d2.terminate(SIGINT, 10.0, took) == 0);
}

TEST_CASE("aero2d says which real-time set-up was refused and why, rt.require makes it fatal", "[daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonYaml y;
  y.rt = "priority: 80, require: true";
  DaemonProcess fatal(dir, {daemon_yaml(dir, rx.port(), y), {}, /*drop_rt_privileges=*/true, {}});
  const int code = fatal.wait_exit(60.0);
  const std::string err = fatal.stderr_text();
  INFO(err);
  CHECK(code == 1);
  CHECK(err.find("SCHED_FIFO priority 80 refused") != std::string::npos);
  CHECK(err.find("RLIMIT_RTPRIO") != std::string::npos);
  CHECK(err.find("mlockall") != std::string::npos);
  CHECK(err.find("RLIMIT_MEMLOCK") != std::string::npos);
  const auto st = fatal.final_status();
  REQUIRE(st.is_object());
  CHECK(st.at("loop").at("ticks") == 0);  // fatal before the first tick
  CHECK(st.at("exit").at("amplifiers") == false);

  // Without require: runs degraded and says so in status.
  TempDir dir2;
  DaemonProcess degraded(dir2, {daemon_yaml(dir2, rx.port()), {}, /*drop_rt_privileges=*/true, {}});
  REQUIRE(degraded.wait_ready(dir2.path() / "ctl.sock"));
  ControlClient c(dir2.path() / "ctl.sock");
  const auto s = c.request(R"({"cmd":"status"})");
  CHECK(s.at("rt").at("degraded") == true);
  CHECK(s.at("rt").at("sched_fifo") == false);
  CHECK(s.at("rt").at("memory_locked") == false);
  CHECK(s.at("rt").at("problems").size() >= 2);
  CHECK(s.at("state") == "armed");
  double took = 0.0;
  CHECK(degraded.terminate(SIGTERM, 10.0, took) == 0);
}

TEST_CASE("aero2d rejects a bad configuration with one line naming file and line and key", "[daemon]") {
  TempDir dir;
  DaemonYaml y;
  y.extra = "telemetry_typo: 1\n";
  DaemonProcess d(dir, {daemon_yaml(dir, 9999, y), {}, false, {}});
  const int code = d.wait_exit(30.0);
  const std::string err = d.stderr_text();
  CHECK(code == 2);
  CHECK(err.find("aero2d.yaml:6:1: telemetry_typo: unknown key") != std::string::npos);
  CHECK(std::count(err.begin(), err.end(), '\n') == 1);
}

TEST_CASE("aero2d notifies systemd: READY after activation then WATCHDOG while the loop runs then STOPPING",
          "[daemon]") {
  // A stand-in for systemd's notification socket: a Unix datagram socket named by $NOTIFY_SOCKET.
  TempDir dir;
  TelemetryReceiver rx;
  const auto notify_path = dir.path() / "notify.sock";
  const int fd = ::socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::strncpy(addr.sun_path, notify_path.c_str(), sizeof addr.sun_path - 1);
  REQUIRE(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0);
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port()),
                        {"--duration", "3"},
                        false,
                        {"NOTIFY_SOCKET=" + notify_path.string(), "WATCHDOG_USEC=400000"}});
  std::vector<std::string> messages;
  const auto t0 = Clock::now();
  bool stopping = false;
  while (!stopping && seconds_since(t0) < 60.0) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 200) <= 0) continue;
    char buf[4096];
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) continue;
    messages.emplace_back(buf, static_cast<std::size_t>(n));
    stopping = messages.back().find("STOPPING=1") != std::string::npos;
  }
  ::close(fd);
  CHECK(d.wait_exit(30.0) == 0);
#ifndef AERO2_HAVE_SYSTEMD
  if (messages.empty()) return;  // a build without libsystemd sends nothing, by design
#endif
  REQUIRE(!messages.empty());
  CHECK(messages.front().find("READY=1") == 0);
  CHECK(messages.front().find("STATUS=armed lqi") != std::string::npos);
  const auto watchdogs =
      std::count_if(messages.begin(), messages.end(), [](const std::string& m) { return m == "WATCHDOG=1"; });
  // 3 s with WatchdogSec = 0.4 s: pinged about every 100 ms while the heartbeat advances (~30).
  std::printf("sd_notify: %zu messages, %ld WATCHDOG=1\n", messages.size(), static_cast<long>(watchdogs));
  CHECK(watchdogs >= 10);
  CHECK(stopping);
  CHECK(messages.back().find("duration reached") != std::string::npos);
}

TEST_CASE("aero2d select switches controllers at steady state without a voltage jump", "[daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonYaml y;
  y.record = ", path: " + (dir.path() / "sel.csv").string();
  y.extra = "daemon: {start_reference_deg: 10}\n";
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  const auto first = c.request(R"({"cmd":"status"})");
  const auto names = first.at("controllers");
  for (const auto& n : names) CHECK(first.at("fallbacks").at(n.get<std::string>()) == 0);
  std::string other;
  for (const auto& n : names) {
    if (n != "lqi") other = n.get<std::string>();
  }
  if (other.empty()) {
    WARN("only lqi is available in this build: the switch is covered by [realtime] with two LQI designs");
    return;
  }
  // Steady state at 10° (≈ 4 s of loop time), then lqi → other → lqi.
  const auto t0 = Clock::now();
  while (seconds_since(t0) < 20.0 && c.request(R"({"cmd":"status"})").at("time_s").get<double>() < 4.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  CHECK(c.request(R"({"cmd":"select","controller":")" + other + "\"}").at("applied") == true);
  std::this_thread::sleep_for(std::chrono::seconds(2));
  CHECK(c.request(R"({"cmd":"select","controller":"lqi"})").at("applied") == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  double took = 0.0;
  REQUIRE(d.terminate(SIGTERM, 10.0, took) == 0);
  std::ifstream csv(dir.path() / "sel.csv");
  std::string line;
  std::getline(csv, line);
  std::string prev_controller;
  double prev_u = 0.0;
  int switches = 0;
  while (std::getline(csv, line)) {
    const auto f = split(line, ',');
    const double u = std::stod(f.at(6));
    const std::string& controller = f.at(8);
    if (!prev_controller.empty() && controller != prev_controller) {
      ++switches;
      std::printf("select %s → %s at tick %s: u %.3f → %.3f V\n", prev_controller.c_str(), controller.c_str(),
                  f.at(1).c_str(), prev_u, u);
      CHECK(std::abs(u - prev_u) < 1.0);
    }
    prev_controller = controller;
    prev_u = u;
  }
  CHECK(switches == 2);
}
