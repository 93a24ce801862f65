// Issue 11 on the real aero2d: a second instance with the same configuration leaves the first one's
// recording alone; SIGKILL at random moments leaves recordings that the reader opens with every complete
// record; the control socket's folder is created however deep; a mapping used as a YAML key exits 2.
// Real-clock tests on the simulated plant (a few seconds each; the machine is shared).
#include <catch2/catch.hpp>
#include <random>

#include "aero2/daemon/run_state_store.hpp"
#include "aero2/daemon/sample_recorder.hpp"
#include "test_daemon_harness.hpp"

using aero2::test::ControlClient;
using aero2::test::daemon_yaml;
using aero2::test::DaemonProcess;
using aero2::test::DaemonYaml;
using aero2::test::TelemetryReceiver;
using aero2::test::TempDir;

TEST_CASE("a second aero2d with the same record.path exits 1 and leaves the first one's recording intact",
          "[daemon][recording]") {
  TempDir dir;
  TelemetryReceiver rx;
  DaemonYaml y;
  y.record = ", path: " + (dir.path() / "run.bin").string() + ", format: binary";
  const std::string yaml = daemon_yaml(dir, rx.port(), y);
  DaemonProcess first(dir, {yaml, {}, false, {}});
  REQUIRE(first.wait_ready(dir.path() / "ctl.sock"));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));

  TempDir dir2;  // its own stdout/stderr files; the same configuration text
  DaemonProcess second(dir2, {yaml, {}, false, {}});
  const int code2 = second.wait_exit(60.0);
  INFO(second.stderr_text());
  CHECK(code2 == 1);
  CHECK_THAT(second.stderr_text(), Catch::Contains("another process is serving"));

  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  double took = 0.0;
  const int code1 = first.terminate(SIGTERM, 30.0, took);
  INFO(first.stderr_text());
  CHECK(code1 == 0);
  const auto st = first.final_status();
  const auto rec = aero2::daemon::read_binary_recording(dir.path() / "run.bin");
  // Gapless and complete: every executed tick once, in order, nothing foreign, nothing torn.
  CHECK(rec.sequence_breaks == 0);
  CHECK(rec.torn_bytes == 0);
  REQUIRE(!rec.records.empty());
  CHECK(rec.records.front().seq == 0);
  CHECK(rec.records.size() == st.at("loop").at("ticks").get<std::uint64_t>());
  CHECK(st.at("record").at("lost") == 0);
  CHECK(st.at("record").at("error") == "");
}

TEST_CASE("SIGKILL at random moments: every recording opens and holds every complete record (20 runs)",
          "[daemon][recording]") {
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> delay_ms(0, 800);
  std::uint64_t max_lost_ticks = 0;
  int torn_binary = 0;
  int torn_csv = 0;
  for (int run = 0; run < 20; ++run) {
    const bool binary = run % 2 == 0;
    TempDir dir;
    TelemetryReceiver rx;
    DaemonYaml y;
    const auto path = dir.path() / (binary ? "k.bin" : "k.csv");
    y.record = ", path: " + path.string() + ", format: " + (binary ? "binary" : "csv");
    DaemonProcess d(dir, {daemon_yaml(dir, rx.port(), y), {}, false, {}});
    REQUIRE(d.wait_ready(dir.path() / "ctl.sock"));
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms(rng)));
    std::uint64_t ticks_before = 0;
    try {
      ControlClient c(dir.path() / "ctl.sock");
      ticks_before = c.request(R"({"cmd":"status"})").at("loop").at("ticks").get<std::uint64_t>();
    } catch (const std::exception&) {
    }
    ::kill(d.pid(), SIGKILL);
    REQUIRE(d.wait_exit(30.0) == 128 + SIGKILL);
    INFO("run " << run << (binary ? " binary" : " csv"));
    std::uint64_t complete = 0;
    if (binary) {
      const auto rec = aero2::daemon::read_binary_recording(path);  // throws on an unreadable file
      CHECK(rec.sequence_breaks == 0);
      CHECK(rec.torn_bytes < sizeof(aero2::daemon::BinaryRecord));
      if (rec.torn_bytes != 0) ++torn_binary;
      for (std::size_t i = 0; i < rec.records.size(); ++i) REQUIRE(rec.records[i].seq == i);
      complete = rec.records.size();
    } else {
      const std::string text = aero2::test::read_text(path);
      REQUIRE(text.rfind("seq,tick,", 0) == 0);
      std::size_t pos = text.find('\n') + 1;
      while (pos < text.size()) {
        const auto nl = text.find('\n', pos);
        if (nl == std::string::npos) {
          ++torn_csv;  // the torn tail: a last line without its newline
          break;
        }
        const std::string line = text.substr(pos, nl - pos);
        REQUIRE(std::count(line.begin(), line.end(), ',') == 19);
        REQUIRE(line.rfind(std::to_string(complete) + ",", 0) == 0);
        ++complete;
        pos = nl + 1;
      }
    }
    // What a crash can lose: the records still queued (the writer hands a batch to the kernel every
    // ≤ 20 ms). The status reply came before the kill, so the file holds at least about that many.
    if (ticks_before > complete) max_lost_ticks = std::max(max_lost_ticks, ticks_before - complete);
    CHECK(complete + 250 >= ticks_before);  // 0.5 s of ticks: generous for the shared machine
  }
  WARN("SIGKILL x20: at most " << max_lost_ticks << " ticks missing against the last status before the kill; "
                               << "torn tails: " << torn_binary << " binary, " << torn_csv << " CSV");
}

TEST_CASE("aero2d creates the control socket's folder however many levels are missing", "[daemon]") {
  TempDir dir;
  TelemetryReceiver rx;
  const auto sock = dir.path() / "a" / "b" / "c" / "ctl.sock";
  std::string yaml = daemon_yaml(dir, rx.port());
  const std::string old = (dir.path() / "ctl.sock").string();
  yaml.replace(yaml.find(old), old.size(), sock.string());
  DaemonProcess d(dir, {yaml, {}, false, {}});
  const bool ready =
      d.wait_ready(sock);  // before: exit 1, "cannot create folder" for two or more missing levels
  INFO(d.stderr_text());   // read once the daemon has written it
  REQUIRE(ready);
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 30.0, took) == 0);
}

TEST_CASE("aero2d exits 2 naming file, line and key for a mapping used as a YAML key", "[daemon][config]") {
  TempDir dir;
  DaemonProcess d(dir, {"loop:\n  ? {x: 1}\n  : 2\n", {}, false, {}});
  const int code = d.wait_exit(30.0);
  const std::string err = d.stderr_text();
  INFO(err);
  CHECK(code == 2);  // before: 1, a yaml-cpp conversion exception without file or key
  CHECK_THAT(err, Catch::Contains("aero2d.yaml:2:5: loop: a mapping used as a key"));
}

// Issue 25 item 1: every daemon on a host kept /var/lib/aero2/last_run.json, so a second simulated daemon
// (its own control socket) read the first one's "running", warned that a run "ended without a clean stop" and
// started disarmed; set-reference then answered applied while nothing moved, and status gave no reason.
// Each daemon now keeps the file of its control socket, and only a physical backend turns a previous crash
// into a disarmed start (test_aero2_backend_daemon.cpp); status says first why nothing moves.
TEST_CASE("daemons on one host keep their own run state, a crashed sim run does not disarm the next",
          "[daemon]") {
  TempDir state;
  TempDir a;
  TempDir b;
  TelemetryReceiver rx;
  DaemonYaml y;
  y.extra = "daemon: {state_directory: " + state.path().string() + "}\n";
  DaemonProcess first(a, {daemon_yaml(a, rx.port(), y), {}, false, {}});
  REQUIRE(first.wait_ready(a.path() / "ctl.sock"));
  // A second daemon beside the first, sharing the state folder: it starts armed, warned of nothing.
  DaemonProcess second(b, {daemon_yaml(b, rx.port(), y), {}, false, {}});
  REQUIRE(second.wait_ready(b.path() / "ctl.sock"));
  ControlClient client(b.path() / "ctl.sock");
  auto st = client.request(R"({"cmd":"status"})");
  INFO(second.stderr_text());
  CHECK(st["state"] == "armed");
  CHECK(st["previous_run"].is_null());
  CHECK(st["not_moving"].is_null());
  CHECK_THAT(second.stderr_text(), !Catch::Contains("ended without a clean stop"));
  double took = 0.0;
  CHECK(second.terminate(SIGTERM, 30.0, took) == 0);
  // The first one crashes; its restart knows (previous_run, a warning) but a simulated plant starts afresh.
  first.terminate(SIGKILL, 30.0, took);
  std::filesystem::remove(a.path() /
                          "ctl.sock");  // what a crash leaves (systemd's RuntimeDirectory clears it)
  TempDir a2;
  std::string yaml = daemon_yaml(a, rx.port(), y);  // the same control socket as the crashed one
  DaemonProcess restarted(a2, {yaml, {}, false, {}});
  REQUIRE(restarted.wait_ready(a.path() / "ctl.sock"));
  ControlClient c2(a.path() / "ctl.sock");
  st = c2.request(R"({"cmd":"status"})");
  INFO(restarted.stderr_text());
  CHECK(st["previous_run"]["state"] == "running");
  CHECK_THAT(restarted.stderr_text(),
             Catch::Contains("ended without a clean stop") && !Catch::Contains("starting disarmed"));
  CHECK(st["state"] == "armed");
  // Disarmed by a person: status says so first, in its text too.
  REQUIRE(c2.request(R"({"cmd":"disarm"})")["ok"] == true);
  for (int i = 0; i < 100 && st["state"] != "disarmed"; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    st = c2.request(R"({"cmd":"status"})");
  }
  CHECK(st["state"] == "disarmed");
  CHECK(st["not_moving"] == "disarmed: the loop writes 0 V until `aero2ctl arm`");
  CHECK(std::filesystem::exists(state.path() /
                                aero2::daemon::RunStateStore::file_name((a.path() / "ctl.sock").string())));
  CHECK(std::filesystem::exists(state.path() /
                                aero2::daemon::RunStateStore::file_name((b.path() / "ctl.sock").string())));
  CHECK_FALSE(std::filesystem::exists(state.path() / "last_run.json"));
  CHECK(restarted.terminate(SIGTERM, 30.0, took) == 0);
}

TEST_CASE("the run-state file is named after the control socket, readable and unique", "[daemon]") {
  using aero2::daemon::RunStateStore;
  CHECK(RunStateStore::file_name("/run/aero2/aero2d.sock").rfind("last_run-run-aero2-aero2d.sock-", 0) == 0);
  CHECK(RunStateStore::file_name("/tmp/a-b") != RunStateStore::file_name("/tmp/a/b"));
  CHECK(RunStateStore::file_name("/tmp/x y").find(' ') == std::string::npos);
  CHECK(RunStateStore::file_name(std::string(300, 'x')).size() < 130);
}
