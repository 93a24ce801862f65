// Issue 11 on the real aero2d: a second instance with the same configuration leaves the first one's
// recording alone; SIGKILL at random moments leaves recordings that the reader opens with every complete
// record; the control socket's folder is created however deep; a mapping used as a YAML key exits 2.
// Real-clock tests on the simulated plant (a few seconds each; the machine is shared).
#include <catch2/catch.hpp>
#include <random>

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
