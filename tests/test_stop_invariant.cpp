// Issue 30's invariant, real clock, the real aero2d: whatever any client, peer process, file or scraper
// does, an operator's `stop` (a new connection, `aero2ctl stop`) and SIGTERM bring the plant to 0 V within
// one tick of being received, and aero2d exits within kExitBoundS (3 s; docs/protocol.md, "Limits").
//
// "Within one tick of being received" is checked by tick numbers in the daemon's own final status: the tick
// the loop had published when the stop was taken (`exit.stop_received_tick`, for `stop` also the reply's
// `tick`) and the last tick, which commands 0 V: at most 2 apart (the tick in progress may complete, the next
// one is the stop tick). Wall-clock bounds are in seconds: this VM has 10–100 ms host stalls.
#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <catch2/catch.hpp>
#include <cstdio>
#include <cstring>
#include <memory>
#include <thread>
#include <vector>

#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::kExitBoundS;
using aero2::test::non_reading_flooder;
using aero2::test::run_aero2ctl;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

namespace {

// The abuse the daemon is under while the operator stops it.
struct Abuse {
  std::vector<std::unique_ptr<ControlClient>> flooders;  // control-socket clients that never read
  std::vector<int> idle_metrics;                         // TCP connections to the metrics port, silent
  ~Abuse() {
    for (const int fd : idle_metrics)
      if (fd >= 0) ::close(fd);
  }
};

void flood_control_socket(Abuse& a, const std::filesystem::path& socket) {
  for (int i = 0; i < 16; ++i) a.flooders.push_back(non_reading_flooder(socket));
}

void open_idle_metrics(Abuse& a, int port, int n) {
  for (int i = 0; i < n; ++i) a.idle_metrics.push_back(aero2::test::silent_tcp_connection(port));
  CHECK(std::count(a.idle_metrics.begin(), a.idle_metrics.end(), -1) == 0);
}

std::string yaml_with_metrics(const TempDir& dir, int telemetry_port, int metrics_port,
                              const std::string& more = "") {
  DaemonYaml y;
  y.extra = "daemon: {state_directory: " + dir.path().string() +
            "}\nmetrics: {listen: 127.0.0.1:" + std::to_string(metrics_port) + "}\n" + more;
  return daemon_yaml(dir, telemetry_port, y);
}

// The stop checks: 0 V at most 2 ticks after the tick the daemon saw when it took the stop, exit 0 within
// kExitBoundS of `since` (when the stop was sent). `received_tick` < 0: read it from the final status.
void check_stopped(DaemonProcess& d, Clock::time_point since, double received_tick = -1.0) {
  const int code = d.wait_exit(kExitBoundS + 10.0);  // then measured against the bound
  const double took = seconds_since(since);
  INFO(d.stderr_text());
  REQUIRE(code == 0);
  const auto fin = d.final_status();
  REQUIRE(fin.is_object());
  const double received =
      received_tick >= 0.0 ? received_tick : fin.at("exit").at("stop_received_tick").get<double>();
  CHECK(fin.at("exit").at("stop_received_tick").get<double>() == received);
  const double ticks = fin.at("tick").get<double>() - received;
  std::printf("  0 V %g ticks after the tick the stop was received at; exited %.2f s after the stop\n", ticks,
              took);
  CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
  CHECK(fin.at("exit").at("amplifiers") == false);
  CHECK(ticks >= 0.0);
  CHECK(ticks <= 2.0);
  CHECK(took <= kExitBoundS);
}

// The loop under the abuse: the ticks it ran from `before` (a status) to the end (the final status) against
// the periods from `before_at` to `stop_at` (when the stop was sent; the loop runs at most 2 ticks more). A
// host stall skips periods; 10 % of the window allows several 100-ms stalls, while a loop blocked by any of
// the abuse would run none.
void check_loop_unaffected(DaemonProcess& d, const nlohmann::json& before, Clock::time_point before_at,
                           Clock::time_point stop_at) {
  const double wall = std::chrono::duration<double>(stop_at - before_at).count();
  const auto fin = d.final_status();
  const auto& l0 = before.at("loop");
  const auto& l1 = fin.at("loop");
  const double ran = l1.at("ticks").get<double>() - l0.at("ticks").get<double>();
  const double periods = wall / 0.002;
  std::printf(
      "  loop under the abuse: %.0f ticks in %.2f s (%.1f %% of the periods), overruns +%g, skipped +%g, "
      "wake-up p99 %g us before, %g us at the end\n",
      ran, wall, 100.0 * ran / periods, l1.at("overruns").get<double>() - l0.at("overruns").get<double>(),
      l1.at("skipped_periods").get<double>() - l0.at("skipped_periods").get<double>(),
      l0.at("wakeup_latency_us").at("p99").get<double>(), l1.at("wakeup_latency_us").at("p99").get<double>());
  CHECK(ran >= 0.9 * periods);
}

}  // namespace

TEST_CASE(
    "SIGTERM under 16 non-reading pipelining clients and 200 idle metrics connections brings 0 V within "
    "one tick and exit within the bound",
    "[daemon][abuse][invariant]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const int port = aero2::test::free_port();
  DaemonProcess d(dir, {yaml_with_metrics(dir, rx.port(), port), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  const auto t_before = Clock::now();
  const auto before = ControlClient(socket).request(R"({"cmd":"status"})");
  Abuse abuse;
  flood_control_socket(abuse, socket);
  open_idle_metrics(abuse, port, 200);
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const auto t_stop = Clock::now();
  ::kill(d.pid(), SIGTERM);
  check_stopped(d, t_stop);
  check_loop_unaffected(d, before, t_before, t_stop);
}

TEST_CASE(
    "aero2ctl stop with every slot busy and 200 idle metrics connections brings 0 V within one tick and "
    "exit within the bound",
    "[daemon][abuse][invariant]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const int port = aero2::test::free_port();
  DaemonProcess d(dir, {yaml_with_metrics(dir, rx.port(), port), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  const auto t_before = Clock::now();
  const auto before = ControlClient(socket).request(R"({"cmd":"status"})");
  // Clients that pipeline status requests and do read the replies: each always has a request in progress,
  // so none is idle or unread; only the reserved seat lets the operator in.
  struct Reader {
    explicit Reader(const std::filesystem::path& socket) : client(socket) {
      thread = std::thread([this] {
        std::string burst;
        for (int k = 0; k < 64; ++k) burst += "{\"cmd\":\"status\"}\n";
        while (!done.load()) {
          try {
            client.send_raw(burst);
            for (int k = 0; k < 64 && !done.load(); ++k)
              if (client.read_line(1.0).empty()) return;
          } catch (...) {
            return;
          }
        }
      });
    }
    ~Reader() {
      done.store(true);
      ::shutdown(client.fd(), SHUT_RDWR);
      thread.join();
    }
    ControlClient client;
    std::atomic<bool> done{false};
    std::thread thread;
  };
  std::vector<std::unique_ptr<Reader>> readers;
  for (int i = 0; i < 16; ++i) readers.push_back(std::make_unique<Reader>(socket));
  Abuse abuse;
  open_idle_metrics(abuse, port, 200);
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));
  const auto t_stop = Clock::now();
  const auto r = run_aero2ctl(socket, "--json stop");
  INFO(r.out);
  REQUIRE(r.code == 0);
  const auto reply = nlohmann::json::parse(r.out);
  check_stopped(d, t_stop, reply.at("tick").get<double>());
  check_loop_unaffected(d, before, t_before, t_stop);
}

// Issue 30's acceptance, all at once: a FIFO as the recording target (case 1), a non-reading external
// controller process (case 2), 16 non-reading pipelining clients (case 3) and 200 idle metrics connections
// (case 4), each fixed on its own (recording files opened O_NOFOLLOW|O_NONBLOCK off the control path; the
// external controller's sends non-blocking with a bound; the reserved seats; civetweb's timeouts).
TEST_CASE(
    "all at once, a FIFO recording, a non-reading external peer, 16 non-reading clients and 200 idle "
    "metrics connections, aero2ctl stop brings 0 V within one tick and exit within the bound",
    "[daemon][abuse][all_at_once]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const auto ext_socket = dir.path() / "ext.sock";
  const int port = aero2::test::free_port();
  // The external controller updates every tick (2 ms), so that a peer that never reads fills its socket
  // buffer within seconds.
  const std::string external = "controllers:\n  external: {socket: " + ext_socket.string() +
                               ", period_ms: 2, deadline_fraction: 0.5}\n";
  DaemonProcess d(dir, {yaml_with_metrics(dir, rx.port(), port, external), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient op(socket);

  // Case 2: the external process connects, then never reads and never replies.
  int peer = -1;
  for (int i = 0; i < 100 && peer < 0; ++i) {
    peer = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    std::strncpy(a.sun_path, ext_socket.c_str(), sizeof a.sun_path - 1);
    if (::connect(peer, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
      ::close(peer);
      peer = -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  REQUIRE(peer >= 0);
  const auto selected = op.request(R"({"cmd":"select","controller":"external"})");
  INFO(selected.dump());
  REQUIRE(selected.value("ok", false));
  const auto t_before = Clock::now();
  const auto before = op.request(R"({"cmd":"status"})");

  // Case 1: a FIFO as the recording target (nobody opens it for reading). The reply is not waited for.
  REQUIRE(::mkfifo((dir.path() / "fifo.csv").c_str(), 0644) == 0);
  ControlClient recorder(socket);
  recorder.send_raw("{\"cmd\":\"record\",\"file\":\"fifo.csv\"}\n");

  // Cases 3 and 4.
  Abuse abuse;
  flood_control_socket(abuse, socket);
  open_idle_metrics(abuse, port, 200);
  // Long enough for the external peer's socket buffer to fill (a state line every 2 ms) and every flooder
  // to pause on its unread replies.
  std::this_thread::sleep_for(std::chrono::seconds(5));
  std::printf("  record fifo.csv replied: %s\n", recorder.read_line(0.1).c_str());

  const auto t_stop = Clock::now();
  const auto r = run_aero2ctl(socket, "--json stop");
  INFO(r.out);
  REQUIRE(r.code == 0);
  const auto reply = nlohmann::json::parse(r.out);
  check_stopped(d, t_stop, reply.at("tick").get<double>());
  check_loop_unaffected(d, before, t_before, t_stop);
  ::close(peer);
}
