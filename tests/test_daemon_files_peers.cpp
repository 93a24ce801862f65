// Issue 30, cases 1, 2 and 8 against the real aero2d: no file in the recordings folder and no external
// controller process can hang the daemon. A FIFO named in `record` (before: the control thread blocked in
// open() holding the daemon's lock; status, stop and SIGTERM hung), a symbolic link named in `record`
// (before: the link's target was truncated and overwritten), and an external controller process that stops
// reading its socket (before: the worker blocked in send() and aero2d never exited after SIGTERM). In each,
// the operator's `stop` on a new connection brings the loop's 0 V within the next tick and the process exits
// within the bound docs/reliability.md and docs/external.md state.
#include <sys/stat.h>

#include <catch2/catch.hpp>
#include <cstdio>

#include "test_daemon_harness.hpp"

using aero2::test::Clock;
using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::read_text;
using aero2::test::seconds_since;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

namespace {

// A request's reply within timeout_s, or null when none came (the daemon hangs).
nlohmann::json reply_within(ControlClient& c, const std::string& line, double timeout_s, double& took_ms) {
  const auto t0 = Clock::now();
  c.send_raw(line + "\n");
  const std::string reply = c.read_line(timeout_s);
  took_ms = seconds_since(t0) * 1e3;
  if (reply.empty()) return nullptr;
  return nlohmann::json::parse(reply);
}

// The operator's stop on a new connection: the loop's last command is 0 V within the next tick after the
// one published when the stop was taken, and the process exits within exit_bound_s.
int stop_within_bounds(DaemonProcess& d, const std::filesystem::path& socket, double exit_bound_s) {
  ControlClient op(socket);
  double stop_ms = 0.0;
  const auto stop = reply_within(op, R"({"cmd":"stop"})", 5.0, stop_ms);
  REQUIRE(stop.is_object());
  REQUIRE(stop.at("ok") == true);
  const auto t_stop = Clock::now();
  const int code = d.wait_exit(10.0);
  const double exit_s = seconds_since(t_stop);
  std::printf("stop: reply %.2f ms, process exited %.3f s after it\n", stop_ms, exit_s);
  CHECK(code >= 0);
  CHECK(exit_s < exit_bound_s);
  const auto fin = d.final_status();
  if (!fin.is_object()) return code;
  CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
  CHECK(fin.at("tick").get<double>() - stop.at("tick").get<double>() <= 2.0);  // the next tick (or the one
                                                                               // in progress, then it)
  return code;
}

}  // namespace

TEST_CASE("a FIFO named in `record` is refused at once, status, stop and SIGTERM keep working",
          "[daemon][recording][hostile]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const auto fifo = dir.path() / "fifo.csv";
  REQUIRE(::mkfifo(fifo.c_str(), 0644) == 0);
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port()), {}, false, {}});
  REQUIRE(d.wait_ready(socket));

  ControlClient c(socket);
  double record_ms = 0.0;
  const auto rec = reply_within(c, R"({"cmd":"record","file":"fifo.csv"})", 3.0, record_ms);
  std::printf("record fifo.csv: reply after %.2f ms: %s\n", record_ms, rec.dump().c_str());
  // Before: no reply at all (the control thread was blocked in open() until something read the FIFO).
  REQUIRE(rec.is_object());
  CHECK(rec.at("ok") == false);
  CHECK_THAT(rec.at("error").get<std::string>(), Catch::Contains("fifo.csv") && Catch::Contains("FIFO"));
  CHECK(record_ms < 1000.0);  // the writer thread answers within its next wake-up; 100 ms is the reply's cap

  // Status from another client, right away.
  ControlClient other(socket);
  double status_ms = 0.0;
  const auto st = reply_within(other, R"({"cmd":"status"})", 3.0, status_ms);
  REQUIRE(st.is_object());
  CHECK(st.at("record").at("active") == false);
  CHECK(status_ms < 1000.0);
  std::printf("status after the FIFO: %.2f ms\n", status_ms);
  CHECK(stop_within_bounds(d, socket, 2.0) == 0);
}

TEST_CASE("`record` on a symbolic link in the recordings folder is refused, the link's target is untouched",
          "[daemon][recording][hostile]") {
  TempDir dir;
  TempDir elsewhere;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const auto target = elsewhere.path() / "precious.txt";
  { std::ofstream(target) << "not a recording\n"; }
  std::filesystem::create_symlink(target, dir.path() / "link.csv");
  std::filesystem::create_symlink(elsewhere.path() / "new.txt", dir.path() / "dangling.csv");
  DaemonProcess d(dir, {daemon_yaml(dir, rx.port()), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  ControlClient c(socket);
  for (const char* name : {"link.csv", "dangling.csv"}) {
    double ms = 0.0;
    const auto rec = reply_within(c, std::string(R"({"cmd":"record","file":")") + name + "\"}", 3.0, ms);
    INFO(name << ": " << rec.dump());
    REQUIRE(rec.is_object());
    CHECK(rec.at("ok") == false);  // before: ok, and the target was truncated and recorded into
    if (rec.at("ok") == false)
      CHECK_THAT(rec.at("error").get<std::string>(), Catch::Contains("symbolic link"));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  CHECK(read_text(target) == "not a recording\n");
  CHECK_FALSE(std::filesystem::exists(elsewhere.path() / "new.txt"));
  // A plain name still records.
  double ms = 0.0;
  const auto ok = reply_within(c, R"({"cmd":"record","file":"plain.csv"})", 3.0, ms);
  REQUIRE(ok.is_object());
  CHECK(ok.at("ok") == true);
  CHECK(stop_within_bounds(d, socket, 2.0) == 0);
  CHECK(read_text(dir.path() / "plain.csv").rfind("seq,tick,", 0) == 0);
}

namespace {

// A peer of the external controller's socket that connects and then never reads (nor replies).
class SilentPeer {
 public:
  explicit SilentPeer(const std::filesystem::path& path) {
    const auto t0 = Clock::now();
    while (seconds_since(t0) < 10.0) {
      fd_ = ::socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
      sockaddr_un addr{};
      addr.sun_family = AF_UNIX;
      std::snprintf(addr.sun_path, sizeof addr.sun_path, "%s", path.c_str());
      if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0) return;
      ::close(fd_);
      fd_ = -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    throw std::runtime_error("cannot connect to " + path.string());
  }
  ~SilentPeer() {
    if (fd_ >= 0) ::close(fd_);
  }
  SilentPeer(const SilentPeer&) = delete;
  SilentPeer& operator=(const SilentPeer&) = delete;

 private:
  int fd_ = -1;
};

std::string external_yaml(const TempDir& dir, int port, const std::string& command) {
  DaemonYaml y;
  y.extra = "controllers:\n  external: {socket: " + (dir.path() / "ext.sock").string() +
            ", period_ms: 2, deadline_fraction: 1" + command + "}\n";
  return daemon_yaml(dir, port, y);
}

// Selects the external controller and waits (≤ 15 s) until status names the peer as not reading.
std::string wait_for_stall(const std::filesystem::path& socket) {
  ControlClient c(socket);
  const auto sel = c.request(R"({"cmd":"select","controller":"external"})");
  REQUIRE(sel.at("ok") == true);
  std::string condition;
  const auto t0 = Clock::now();
  while (seconds_since(t0) < 15.0) {
    const auto st = c.request(R"({"cmd":"status"})", 3.0);
    condition = st.at("conditions").value("external", std::string());
    if (condition.find("stopped reading") != std::string::npos) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  std::printf("external peer that never reads: condition after %.2f s: '%s'\n", seconds_since(t0),
              condition.c_str());
  return condition;
}

}  // namespace

TEST_CASE("an external controller process that stops reading is disconnected, SIGTERM exits within 1 s",
          "[daemon][external][hostile]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  DaemonProcess d(dir, {external_yaml(dir, rx.port(), ""), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  SilentPeer peer(dir.path() / "ext.sock");
  // Before: the condition stayed empty (`{}`) while the worker hung in send().
  const std::string condition = wait_for_stall(socket);
  CHECK_THAT(condition, Catch::Contains("stopped reading"));
  // 2-ms states into a socket nobody reads: the kernel buffer fills within about a second, then the send
  // waits 100 ms and the peer is dropped; the loop ran LQI meanwhile (the fallback).
  double took = 0.0;
  const int code = d.terminate(SIGTERM, 10.0, took);
  std::printf("SIGTERM with a peer that never reads: exit %d after %.3f s\n", code, took);
  REQUIRE(code == 0);  // before: -1 (still running 10 s after SIGTERM)
  CHECK(took < 1.0);
  const auto fin = d.final_status();
  CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
}

TEST_CASE("an external controller `command` that stops reading and ignores SIGTERM: exit within 3 s",
          "[daemon][external][hostile]") {
  // The daemon started the process itself: after the worker let go of it, the controller's destructor sends
  // SIGTERM, waits 2 s, then SIGKILL. Bound: 2 s grace + the 100-ms send bound + the ordinary exit.
  TempDir dir;
  TelemetryReceiver rx;
  const auto socket = dir.path() / "ctl.sock";
  const auto script = dir.path() / "silent.py";
  {
    std::ofstream(script) << "import os, signal, socket, time\n"
                             "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
                             "s = socket.socket(socket.AF_UNIX)\n"
                             "s.connect(os.environ['AERO2_EXTERNAL_SOCKET'])\n"
                             "parent = os.getppid()\n"
                             "while os.getppid() == parent:  # until aero2d is gone (SIGKILL)\n"
                             "    time.sleep(0.1)\n";
  }
  DaemonProcess d(
      dir, {external_yaml(dir, rx.port(), ", command: [python3, " + script.string() + "]"), {}, false, {}});
  REQUIRE(d.wait_ready(socket));
  const std::string condition = wait_for_stall(socket);
  CHECK_THAT(condition, Catch::Contains("stopped reading"));
  double took = 0.0;
  const int code = d.terminate(SIGTERM, 10.0, took);
  std::printf("SIGTERM with a started process that never reads and ignores SIGTERM: exit %d after %.3f s\n",
              code, took);
  REQUIRE(code == 0);
  CHECK(took < 3.0);
}
