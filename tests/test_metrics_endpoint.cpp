// aero2d's Prometheus endpoint (docs/metrics.md): the real daemon on the simulated plant, scraped over HTTP
// by a small client, the body parsed with a parser of the text exposition format
// (prometheus_text_parser.hpp), the values compared with the control socket's `status` and with the telemetry
// sample of the same tick; off unless configured; a bad metrics.listen is a configuration error naming file,
// line and key.
#include <dirent.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>

#include "aero2/cli/cli.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/daemon/metrics_families.hpp"
#include "aero2/system/system_config.hpp"
#include "prometheus_text_parser.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::free_port;
using aero2::test::http_get;
using aero2::test::HttpReply;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;
namespace prom = aero2::test::prom;

namespace {

prom::Exposition scrape(int port) {
  const HttpReply r = http_get(port);
  REQUIRE(r.status == 200);
  CHECK(r.headers.find("Content-Type: text/plain") != std::string::npos);
  prom::Exposition e = prom::parse(r.body);
  prom::validate(e);
  return e;
}

// The TCP sockets process `pid` listens on (its fds' socket inodes matched against /proc/net/tcp{,6}).
int listening_tcp_sockets(pid_t pid) {
  std::set<std::string> inodes;
  const std::string fd_dir = "/proc/" + std::to_string(pid) + "/fd";
  for (const auto& entry : std::filesystem::directory_iterator(fd_dir)) {
    std::error_code ec;
    const auto target = std::filesystem::read_symlink(entry.path(), ec).string();
    if (target.rfind("socket:[", 0) == 0) inodes.insert(target.substr(8, target.size() - 9));
  }
  int n = 0;
  for (const char* table : {"/proc/net/tcp", "/proc/net/tcp6"}) {
    std::ifstream in(table);
    std::string line;
    std::getline(in, line);  // header
    while (std::getline(in, line)) {
      std::istringstream f(line);
      std::string sl, local, remote, state, queues, timer, retr, uid, timeout, inode;
      f >> sl >> local >> remote >> state >> queues >> timer >> retr >> uid >> timeout >> inode;
      if (state == "0A" && inodes.count(inode) != 0) ++n;  // 0A: TCP_LISTEN
    }
  }
  return n;
}

std::string metrics_yaml(const TempDir& dir, int telemetry_port, const std::string& metrics) {
  DaemonYaml y;
  y.extra = "daemon: {state_directory: " + dir.path().string() + "}\n" + metrics;
  return daemon_yaml(dir, telemetry_port, y);
}

}  // namespace

TEST_CASE("the exposition parser reads the format's features and refuses what is not the format",
          "[metrics]") {
  const std::string body =
      "# A comment\n"
      "# HELP a_total Counts \\\\ things\\nsecond line\n"
      "# TYPE a_total counter\n"
      "a_total{path=\"/x\",msg=\"say \\\"hi\\\"\\n\\\\\"} 3 1700000000000\n"
      "a_total{path=\"/y\",} 1.5e3\n"
      "# TYPE g gauge\n"
      "g NaN\n"
      "# TYPE h histogram\n"
      "h_bucket{le=\"0.1\"} 1\n"
      "h_bucket{le=\"1\"} 4\n"
      "h_bucket{le=\"+Inf\"} 5\n"
      "h_sum 2.5\n"
      "h_count 5\n";
  const auto e = prom::parse(body);
  prom::validate(e);
  CHECK(e.families.at("a_total").help == "Counts \\ things\nsecond line");
  CHECK(e.families.at("a_total").type == "counter");
  const auto* first = e.find("a_total", {{"path", "/x"}}).at(0);
  CHECK(first->labels.at("msg") == "say \"hi\"\n\\");
  CHECK(first->timestamp_ms == 1700000000000LL);
  CHECK(e.value("a_total", {{"path", "/y"}}) == 1500.0);
  CHECK(std::isnan(e.value("g")));
  CHECK(e.value("h_count") == 5.0);

  // Syntax errors.
  for (const char* bad : {"m{a=\"x} 1\n", "m{a=x} 1\n", "m 1 2 3\n", "m one\n", "m{a=\"\\q\"} 1\n", "9m 1\n",
                          "# TYPE m fancy\n", "m{a=\"1\",a=\"2\"} 1\n", "m 0x10\n"}) {
    INFO(bad);
    CHECK_THROWS_AS(prom::parse(bad), std::runtime_error);
  }
  // Rules across lines.
  for (const char* bad : {
           "m 1\n",                       // no TYPE
           "# TYPE m gauge\nm 1\nm 2\n",  // duplicate series
           "# TYPE h histogram\nh_bucket{le=\"1\"} 2\nh_bucket{le=\"+Inf\"} 1\nh_count 1\n",  // not
                                                                                              // cumulative
           "# TYPE h histogram\nh_bucket{le=\"1\"} 1\nh_bucket{le=\"+Inf\"} 2\nh_count 3\n",  // +Inf != count
           "# TYPE h histogram\nh_bucket{le=\"1\"} 1\nh_count 1\n",                           // no +Inf
           "# TYPE c counter\nc -1\n",  // negative counter
       }) {
    INFO(bad);
    CHECK_THROWS_AS(prom::validate(prom::parse(bad)), std::runtime_error);
  }
}

TEST_CASE("aero2d's metrics endpoint parses and agrees with status and telemetry within one sample",
          "[metrics][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const int port = free_port();
  DaemonProcess d(
      dir, {metrics_yaml(dir, rx.port(), "metrics: {listen: 127.0.0.1:" + std::to_string(port) + "}\n"),
            {},
            false,
            {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  REQUIRE(c.request(R"({"cmd":"set_reference","deg":10})").value("ok", false));
  std::this_thread::sleep_for(std::chrono::seconds(3));  // near steady state: pitch changes slowly

  for (int round = 0; round < 5; ++round) {
    INFO("round " << round);
    const auto before = c.request(R"({"cmd":"status"})");
    const auto e = scrape(port);
    const auto after = c.request(R"({"cmd":"status"})");
    REQUIRE(before.value("ok", false));
    REQUIRE(after.value("ok", false));

    // Every family of docs/metrics.md is there, with HELP and TYPE.
    for (const char* name : {"aero2_build_info",
                             "aero2_uptime_seconds",
                             "aero2_state",
                             "aero2_controller_active",
                             "aero2_controller_fallbacks_total",
                             "aero2_select_refusals_total",
                             "aero2_pitch_degrees",
                             "aero2_reference_degrees",
                             "aero2_voltage_volts",
                             "aero2_motor_current_amperes",
                             "aero2_loop_tick",
                             "aero2_loop_ticks_total",
                             "aero2_loop_overruns_total",
                             "aero2_loop_skipped_periods_total",
                             "aero2_loop_wakeup_latency_seconds",
                             "aero2_fault",
                             "aero2_faults_total",
                             "aero2_amplifiers_enabled",
                             "aero2_rt_degraded",
                             "aero2_safety_interventions_total"}) {
      INFO(name);
      REQUIRE(e.families.count(name) == 1);
      CHECK(e.families.at(name).has_help);
      CHECK_FALSE(e.families.at(name).help.empty());
    }
    CHECK(e.families.at("aero2_loop_wakeup_latency_seconds").type == "histogram");
    CHECK(e.families.at("aero2_loop_overruns_total").type == "counter");
    CHECK(e.families.at("aero2_pitch_degrees").type == "gauge");
    const auto build = e.find("aero2_build_info");
    REQUIRE(build.size() == 1);
    CHECK(build[0]->labels.at("version") == aero2::cli::version());
    const std::string git = build[0]->labels.at("git");  // the commit at configure time, or "unknown"
    CHECK((git == "unknown" ||
           (git.size() == 12 && git.find_first_not_of("0123456789abcdef") == std::string::npos)));

    // The scrape's tick lies between the two status replies': its values are of one sample in between.
    const double tick = e.value("aero2_loop_tick");
    CHECK(tick >= before.at("tick").get<double>());
    CHECK(tick <= after.at("tick").get<double>());
    const auto overruns = e.value("aero2_loop_overruns_total");
    CHECK(overruns >= before.at("loop").at("overruns").get<double>());
    CHECK(overruns <= after.at("loop").at("overruns").get<double>());
    const auto skipped = e.value("aero2_loop_skipped_periods_total");
    CHECK(skipped >= before.at("loop").at("skipped_periods").get<double>());
    CHECK(skipped <= after.at("loop").at("skipped_periods").get<double>());
    CHECK(e.value("aero2_reference_degrees") == Approx(10.0).margin(1e-9));
    CHECK(e.value("aero2_reference_degrees") == Approx(after.at("reference_deg").get<double>()).margin(1e-9));
    const double pitch = e.value("aero2_pitch_degrees");
    const double p0 = before.at("pitch_deg").get<double>(), p1 = after.at("pitch_deg").get<double>();
    CHECK(pitch >= std::min(p0, p1) - 0.05);  // the beam moves < 0.05° between the replies at steady state
    CHECK(pitch <= std::max(p0, p1) + 0.05);
    CHECK(e.value("aero2_controller_active", {{"controller", after.at("controller").get<std::string>()}}) ==
          1.0);
    CHECK(e.find("aero2_controller_active").size() == after.at("controllers").size());
    double active = 0;
    for (const auto* s : e.find("aero2_controller_active")) active += s->value;
    CHECK(active == 1.0);
    CHECK(e.value("aero2_state", {{"state", after.at("state").get<std::string>()}}) == 1.0);
    CHECK(e.value("aero2_state", {{"state", "faulted"}}) == 0.0);
    CHECK(e.find("aero2_fault").empty());  // no fault: no series
    CHECK(e.value("aero2_amplifiers_enabled") == 1.0);
    CHECK(e.value("aero2_uptime_seconds") >= before.at("uptime_s").get<double>());
    CHECK(e.value("aero2_uptime_seconds") <= after.at("uptime_s").get<double>());
    for (const auto& [name, n] : after.at("fallbacks").items())
      CHECK(e.value("aero2_controller_fallbacks_total", {{"controller", name}}) <= n.get<double>());

    // The histogram counts every wake-up of the loop so far, like status' count, and its buckets are the
    // documented ones (+Inf added by the format).
    const double count = e.value("aero2_loop_wakeup_latency_seconds_count");
    CHECK(count >= before.at("loop").at("wakeup_latency_us").at("count").get<double>());
    CHECK(count <= after.at("loop").at("wakeup_latency_us").at("count").get<double>());
    CHECK(e.find("aero2_loop_wakeup_latency_seconds_bucket").size() ==
          aero2::daemon::kWakeupBucketsUs.size() + 1);
    CHECK(e.value("aero2_loop_wakeup_latency_seconds_bucket", {{"le", "0.002"}}) <= count);
    const double mean_s = e.value("aero2_loop_wakeup_latency_seconds_sum") / count;
    CHECK(mean_s * 1e6 ==
          Approx(after.at("loop").at("wakeup_latency_us").at("mean").get<double>()).epsilon(0.2));

    // The telemetry datagram of that very tick carries the same pitch, reference and voltage (to its 4
    // decimals): the scrape's values are one sample's.
    const auto t0 = Clock::now();
    const nlohmann::json* same = nullptr;
    std::vector<nlohmann::json> grams;
    while (same == nullptr && seconds_since(t0) < 5.0) {
      grams = rx.datagrams();
      for (const auto& g : grams)
        if (g.at("aero2").at("tick").get<double>() == tick) same = &g;
      if (same == nullptr) std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    REQUIRE(same != nullptr);
    const auto& a = same->at("aero2");
    CHECK(pitch == Approx(a.at("pitch_deg").get<double>()).margin(6e-5));
    CHECK(e.value("aero2_reference_degrees") == Approx(a.at("reference_deg").get<double>()).margin(6e-5));
    CHECK(e.value("aero2_voltage_volts") == Approx(a.at("voltage").get<double>()).margin(6e-5));
    CHECK(a.at("controller") == after.at("controller"));
  }

  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
  // After the stop the endpoint is gone with the process.
  CHECK_THROWS(http_get(port));
}

TEST_CASE("aero2d listens on no TCP port unless metrics.listen is configured", "[metrics][daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  {
    DaemonProcess d(dir, {metrics_yaml(dir, rx.port(), ""), {}, false, {}});
    REQUIRE(d.wait_ready(socket));
    CHECK(listening_tcp_sockets(d.pid()) == 0);
    double took = 0.0;
    CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
  }
  {
    // The same check sees the endpoint when it is configured (the check can fail).
    const int port = free_port();
    DaemonProcess d(
        dir, {metrics_yaml(dir, rx.port(), "metrics: {listen: 127.0.0.1:" + std::to_string(port) + "}\n"),
              {},
              false,
              {}});
    REQUIRE(d.wait_ready(socket));
    CHECK(listening_tcp_sockets(d.pid()) == 1);
    CHECK(http_get(port).status == 200);
    double took = 0.0;
    CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
  }
}

TEST_CASE("a bad metrics.listen is a configuration error naming file, line and key", "[metrics][config]") {
  TempDir dir;
  const auto file = dir.path() / "aero2d.yaml";
  const auto load = [&](const std::string& metrics) {
    std::ofstream(file) << "controller: lqi\n" << metrics;
    return aero2::config::load_system_config(file);
  };
  for (const char* bad : {"metrics: {listen: 0.0.0.0:9871}\n", "metrics: {listen: 192.168.1.20:9871}\n",
                          "metrics: {listen: '[::]:9871'}\n", "metrics: {listen: 127.0.0.1:99999}\n",
                          "metrics: {listen: 127.0.0.1}\n", "metrics: {listen: localhost:9871}\n",
                          "metrics: {listen: ''}\n", "metrics: {listen: '[::1]:9871'}\n"}) {
    INFO(bad);
    try {
      (void)load(bad);
      FAIL("accepted");
    } catch (const aero2::config::ConfigError& e) {
      const std::string what = e.what();
      CHECK(what.find(file.string() + ":2:") != std::string::npos);
      CHECK(what.find("metrics.listen") != std::string::npos);
    }
  }
  try {
    (void)load("metrics: {listen: 0.0.0.0:9871}\n");
  } catch (const aero2::config::ConfigError& e) {
    CHECK(std::string(e.what()).find("allow_remote") != std::string::npos);  // says how to allow it
  }
  try {
    (void)load("metrics: {listen: 127.0.0.1:9871, alow_remote: true}\n");
    FAIL("accepted a misspelt key");
  } catch (const aero2::config::ConfigError& e) {
    CHECK(std::string(e.what()).find("metrics.alow_remote") != std::string::npos);
  }

  // Accepted: loopback, and any address when allow_remote says so explicitly; absent: off.
  CHECK_FALSE(load("").daemon.metrics.enabled);
  const auto v4 = load("metrics: {listen: 127.0.0.1:9871}\n").daemon.metrics;
  CHECK(v4.enabled);
  CHECK(v4.host == "127.0.0.1");
  CHECK(v4.port == 9871);
  const auto remote = load("metrics: {listen: 0.0.0.0:9871, allow_remote: true}\n").daemon.metrics;
  CHECK(remote.enabled);
  CHECK(remote.host == "0.0.0.0");
}

TEST_CASE("aero2d exits 2 naming file, line and key for a non-loopback metrics.listen, 1 for a port in use",
          "[metrics][daemon]") {
  TempDir dir;
  {
    DaemonProcess d(dir, {metrics_yaml(dir, 9999, "metrics: {listen: 0.0.0.0:9871}\n"), {}, false, {}});
    CHECK(d.wait_exit(30.0) == 2);
    const std::string err = d.stderr_text();
    CHECK(err.find("aero2d.yaml:") != std::string::npos);
    CHECK(err.find("metrics.listen") != std::string::npos);
    CHECK(std::count(err.begin(), err.end(), '\n') == 1);
  }
  {
    // A port someone else holds: the start ends before the backend is configured, saying which address.
    const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    REQUIRE(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0);
    REQUIRE(::listen(fd, 1) == 0);
    socklen_t len = sizeof a;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    const std::string address = "127.0.0.1:" + std::to_string(ntohs(a.sin_port));
    DaemonProcess d(dir, {metrics_yaml(dir, 9999, "metrics: {listen: " + address + "}\n"), {}, false, {}});
    CHECK(d.wait_exit(30.0) == 1);
    const std::string err = d.stderr_text();
    CHECK(err.find("metrics.listen " + address + ": cannot listen") != std::string::npos);
    CHECK(err.find("running:") == std::string::npos);
    ::close(fd);
  }
}

namespace {

// Seconds one GET /metrics took, answered 200 with a body; -1 when it failed or took longer than timeout_s.
double timed_scrape(int port, double timeout_s = 10.0) {
  const auto t = Clock::now();
  try {
    const HttpReply r = http_get(port, "/metrics", timeout_s);
    if (r.status != 200 || r.body.find("aero2_loop_tick") == std::string::npos) return -1.0;
  } catch (const std::exception&) {
    return -1.0;
  }
  return seconds_since(t);
}

}  // namespace

// Issue 30 case 4. The endpoint had one HTTP thread: one silent TCP connection delayed a scrape by 29.8 s
// (civetweb's default 30-s request timeout), two by 60 s; a slowloris the same; 223 idle connections made new
// ones time out. Now it serves up to 128 connections at once and cuts each at the 1-s request timeout
// (docs/metrics.md, "Under abuse"). Bounds: with 1 and 10 silent connections a scrape does not wait for any
// of them (0.5 s, half the request timeout, allowing for this VM's host stalls); with 200 the 72 beyond the
// 128 threads are served after the first 128 time out: at most one request timeout (1 s) plus 1.5 s of
// slack. A slowloris is closed within the request timeout plus the same slack, and the control socket
// answers meanwhile.
TEST_CASE(
    "a scrape answers while 1, 10 and 200 silent connections are open, and a slowloris request is cut at "
    "the request timeout",
    "[metrics][daemon][abuse]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const int port = free_port();
  DaemonProcess d(
      dir, {metrics_yaml(dir, rx.port(), "metrics: {listen: 127.0.0.1:" + std::to_string(port) + "}\n"),
            {},
            false,
            {}});
  REQUIRE(d.wait_ready(socket));
  const double unloaded = timed_scrape(port);
  REQUIRE(unloaded >= 0.0);
  for (const int n : {1, 10, 200}) {
    std::vector<int> silent;
    for (int i = 0; i < n; ++i) silent.push_back(aero2::test::silent_tcp_connection(port));
    CHECK(std::count(silent.begin(), silent.end(), -1) == 0);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // all of them taken by the server
    const double took = timed_scrape(port);
    const auto t_status = Clock::now();
    const bool status_ok = ControlClient(socket).request(R"({"cmd":"status"})", 5.0).value("ok", false);
    const double status_s = seconds_since(t_status);
    std::printf("%d silent connections: scrape %.1f ms (unloaded %.1f ms), control-socket status %.1f ms\n",
                n, took * 1e3, unloaded * 1e3, status_s * 1e3);
    INFO(n << " silent connections: scrape " << took << " s");
    CHECK(took >= 0.0);
    CHECK(took <= (n <= 10 ? 0.5 : 2.5));
    CHECK(status_ok);
    CHECK(status_s <= 0.5);
    for (const int fd : silent)
      if (fd >= 0) ::close(fd);
  }

  // Slowloris: a request whose header arrives one byte every 100 ms never completes; the server closes it.
  const int slow = aero2::test::silent_tcp_connection(port);
  REQUIRE(slow >= 0);
  const std::string start = "GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ";
  REQUIRE(::send(slow, start.data(), start.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(start.size()));
  const auto t_slow = Clock::now();
  double scrape_during = -2.0;
  bool closed = false;
  while (!closed && seconds_since(t_slow) < 10.0) {
    pollfd p{slow, POLLIN, 0};
    if (::poll(&p, 1, 100) > 0) {
      char buf[4096];
      closed = ::recv(slow, buf, sizeof buf, MSG_DONTWAIT) <= 0;  // EOF or reset: the server closed it
      if (closed) break;
    }
    if (::send(slow, "a", 1, MSG_NOSIGNAL) != 1) closed = true;
    if (scrape_during == -2.0 && seconds_since(t_slow) > 0.3) scrape_during = timed_scrape(port);
  }
  const double slow_s = seconds_since(t_slow);
  ::close(slow);
  std::printf("slowloris closed after %.2f s; a scrape meanwhile %.1f ms\n", slow_s, scrape_during * 1e3);
  CHECK(closed);
  CHECK(slow_s <= 2.5);
  CHECK(scrape_during >= 0.0);
  CHECK(scrape_during <= 0.5);
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 10.0, took) == 0);
  CHECK(took <= aero2::test::kExitBoundS);
}
