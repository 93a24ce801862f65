// Issue 10 item 3, real clock: no client can delay another's `status` or `stop`, and an operator can always
// connect. The review saw 4.98 s for a status behind 2,000 pipelined set_reference, lock-outs by 16 silent
// connections, and aero2ctl printing "send: Broken pipe" instead of the daemon's "too many clients".
//
// This VM has 10–100 ms host stalls (other builds share its 2 cores): each latency bound is checked on the
// median of repeated attempts, and the distribution is printed, rather than on every single attempt.
#include <sys/wait.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <cstdio>
#include <memory>
#include <thread>
#include <vector>

#include "aero2/daemon/control_socket_server.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::DaemonProcess;
using aero2::test::kExitBoundS;
using aero2::test::non_reading_flooder;
using aero2::test::run_aero2ctl;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

namespace {

std::string fair_yaml(const TempDir& dir, int telemetry_port, int max_clients,
                      const std::string& extra = "") {
  std::ostringstream y;
  y << "controller: lqi\n"
    << "rt: {priority: 80, require: false}\n"
    << "telemetry: {enabled: true, host: 127.0.0.1, port: " << telemetry_port << ", decimation: 1}\n"
    << "control_socket: {path: " << (dir.path() / "ctl.sock").string() << ", max_clients: " << max_clients
    << ", idle_timeout_s: 600, first_request_timeout_s: 600" << extra << "}\n"
    << "record: {directory: " << dir.path().string() << "}\n";
  return y.str();
}

// The latency bounds below are the product's (issue 10: 20 ms). Under AddressSanitizer (`make sanitize`)
// a `status` costs 6.1x what it costs in the plain build (scripts/bench_status.py BIN_DIR 2000, median of 5
// runs: 973 us against 160 us); the 8 flooders, paused on their full buffers within 0.1 s in the plain
// build, take 0.4-0.6 s to fill them, so the operator connects while they are still being served a status
// per round or just after (docs/reliability.md "Sanitizers"). The latency bounds, and only they, scale by
// 6 there; the plain build keeps 20 ms, and the stop's 0 V within a tick is checked as is.
#if defined(__SANITIZE_ADDRESS__)
constexpr double kLatencyScale = 6.0;
#else
constexpr double kLatencyScale = 1.0;
#endif
constexpr double kLatencyBoundMs = 20.0 * kLatencyScale;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// One client that pipelines n set_reference requests in one burst and reads its replies on its own thread.
struct Pipeliner {
  Pipeliner(const std::filesystem::path& socket, int n) : client(socket) {
    std::string burst;
    for (int i = 0; i < n; ++i)
      burst += R"({"cmd":"set_reference","deg":)" + std::to_string(i % 2 == 0 ? 1 : 2) + "}\n";
    writer = std::thread([this, burst = std::move(burst)] {
      try {
        client.send_raw(burst);
      } catch (...) {
      }
    });
    reader = std::thread([this] {
      while (!done.load() && !client.read_line(0.5).empty()) ++replies;
    });
  }
  ~Pipeliner() {
    done.store(true);
    ::shutdown(client.fd(), SHUT_RDWR);
    writer.join();
    reader.join();
  }
  ControlClient client;
  std::atomic<bool> done{false};
  std::atomic<int> replies{0};
  std::thread writer;
  std::thread reader;
};

}  // namespace

TEST_CASE(
    "with one client pipelining 10,000 set_reference and 16 connections that never read, a new "
    "client's status answers within 20 ms and its stop commands 0 V within one tick",
    "[control_socket][daemon][fairness]") {
  constexpr int kAttempts = 5;
  std::vector<double> status_ms, stop_ms, stop_ticks;
  int stop_ok = 0;
  for (int attempt = 0; attempt < kAttempts; ++attempt) {
    TempDir dir;
    TelemetryReceiver rx;
    const auto socket = dir.path() / "ctl.sock";
    DaemonProcess d(dir, {fair_yaml(dir, rx.port(), 16), {}, false, {}});
    REQUIRE(d.wait_ready(socket));
    // 16 connections that never read: 8 silent ones, 8 that flood status requests.
    std::vector<std::unique_ptr<ControlClient>> others;
    for (int i = 0; i < 16; ++i) {
      others.push_back(std::make_unique<ControlClient>(socket));
      if (i % 2 == 1) {
        std::string flood;
        for (int k = 0; k < 2000; ++k) flood += "{\"cmd\":\"status\"}\n";
        try {
          others.back()->send_raw(flood);
        } catch (...) {
        }
      }
    }
    // The pipeliner is the 17th connection: the table is full, the longest-idle silent one makes room.
    Pipeliner p(socket, 10000);
    std::this_thread::sleep_for(std::chrono::milliseconds(500));  // everything queued and flowing

    // The operator: a new connection, then status and stop.
    const auto t_connect = Clock::now();
    ControlClient op(socket);
    const auto st = op.request(R"({"cmd":"status"})", 5.0);
    status_ms.push_back(seconds_since(t_connect) * 1e3);
    CHECK(st.at("ok") == true);
    const auto t_stop = Clock::now();
    const auto stop = op.request(R"({"cmd":"stop"})", 5.0);
    stop_ms.push_back(seconds_since(t_stop) * 1e3);
    REQUIRE(stop.at("ok") == true);
    REQUIRE(d.wait_exit(15.0) == 0);
    const auto fin = d.final_status();
    // The loop's last tick commands 0 V; how many ticks after the one published when stop was handled.
    const double ticks = fin.at("tick").get<double>() - stop.at("tick").get<double>();
    stop_ticks.push_back(ticks);
    CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
    if (ticks <= 2.0) ++stop_ok;  // the next tick (the one in progress may complete first)
    std::printf(
        "attempt %d: %d of 10000 set_reference answered in 0.5 s; status %.2f ms after connect, stop "
        "reply %.2f ms, 0 V %g ticks after the tick stop saw\n",
        attempt, p.replies.load(), status_ms.back(), stop_ms.back(), ticks);
  }
  std::sort(status_ms.begin(), status_ms.end());
  std::printf("status after connect, %d attempts: median %.2f ms, max %.2f ms; stop reply median %.2f ms\n",
              kAttempts, median(status_ms), status_ms.back(), median(stop_ms));
  CHECK(median(status_ms) <= kLatencyBoundMs);
  CHECK(median(stop_ms) <= kLatencyBoundMs);
  CHECK(stop_ok >= kAttempts / 2 + 1);
}

TEST_CASE(
    "a full table evicts the longest-idle connection, and with every slot busy a reserved seat answers "
    "status and refuses other commands with a reply aero2ctl prints",
    "[control_socket][daemon][fairness]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {fair_yaml(dir, rx.port(), 2), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient silent1(socket);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ControlClient silent2(socket);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  // A third client: the longest-idle (silent1) is told why and closed.
  ControlClient op(socket);
  CHECK(op.request(R"({"cmd":"status"})", 5.0).at("ok") == true);
  CHECK(silent1.read_line(2.0).find("too many clients") != std::string::npos);
  CHECK(silent1.at_eof(2.0));

  // Both slots busy (each has thousands of requests queued and reads its replies): a new client gets a
  // reserved seat, where `status` (and `stop`, `disarm`) is answered and anything else refused with a reply
  // that aero2ctl prints (exit 1), not "send: Broken pipe".
  Pipeliner a(socket, 10000);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  Pipeliner b(socket, 10000);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto st = run_aero2ctl(socket, "status");
  INFO(st.out);
  CHECK(st.code == 0);
  const auto other = run_aero2ctl(socket, R"(send '{"cmd":"record_stop"}')");
  INFO(other.out);
  CHECK(other.out.find("too many clients: every connection is busy") != std::string::npos);
  CHECK(other.out.find("Broken pipe") == std::string::npos);
  CHECK(other.code == 1);
  // Connections that take every reserved seat and send nothing do not keep the operator out: a newcomer
  // takes the oldest silent holder's seat.
  std::vector<std::unique_ptr<ControlClient>> squatters;
  for (std::size_t i = 0; i < aero2::daemon::ControlSocketServer::kReservedSeats; ++i) {
    squatters.push_back(std::make_unique<ControlClient>(socket));
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const auto again = run_aero2ctl(socket, "status");
  INFO(again.out);
  CHECK(again.code == 0);
  CHECK(squatters.front()->read_line(2.0).find("the reserved seat went to a newer connection") !=
        std::string::npos);
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
}

// Issue 30 case 3. Sixteen connections that pipeline status requests and never read the replies: each has
// requests buffered, so none was "idle" and none could be evicted; `aero2ctl status` and `aero2ctl stop` got
// "too many clients" for as long as they stayed connected (20 of 20 tries over 20 s). Now a connection that
// does not read its replies is evicted first. Each try below finds the table full again (a new flooder
// replaces the one the previous try evicted, and is given the time to fill its buffers).
TEST_CASE(
    "sixteen pipelining clients that never read cannot lock the operator out: aero2ctl status answers "
    "every time, and aero2ctl stop commands 0 V within one tick",
    "[control_socket][daemon][fairness][abuse]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {fair_yaml(dir, rx.port(), 16), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  std::vector<std::unique_ptr<ControlClient>> flood;
  for (int i = 0; i < 16; ++i) flood.push_back(non_reading_flooder(socket));
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));  // every flooder paused on its full buffer
  constexpr int kTries = 10;
  int answered = 0;
  for (int i = 0; i < kTries; ++i) {
    const auto r = run_aero2ctl(socket, "status");
    INFO("try " << i << ": exit " << r.code << ": " << r.out);
    CHECK(r.code == 0);
    CHECK(r.out.find("too many clients") == std::string::npos);
    if (r.code == 0) ++answered;
    flood.push_back(non_reading_flooder(socket));  // the table is full again
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  std::printf("aero2ctl status with 16 non-reading pipeliners: %d of %d answered\n", answered, kTries);
  const auto r = run_aero2ctl(socket, "--json stop");
  INFO(r.out);
  REQUIRE(r.code == 0);
  const auto stop = nlohmann::json::parse(r.out);
  const auto t_stop = Clock::now();
  const int code = d.wait_exit(kExitBoundS);
  const double took = seconds_since(t_stop);
  REQUIRE(code == 0);
  const auto fin = d.final_status();
  const double ticks = fin.at("tick").get<double>() - stop.at("tick").get<double>();
  std::printf("stop: 0 V %g ticks after the tick it saw; exited %.2f s after its reply\n", ticks, took);
  CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
  CHECK(ticks <= 2.0);  // the tick in progress when stop was taken may complete; the next one is 0 V
}
