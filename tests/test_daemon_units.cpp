// The daemon's pieces in-process: its configuration sections, the telemetry datagram encoding and the
// recorder's loss detection and binary format.
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <nlohmann/json.hpp>
#include <thread>

#include "aero2/daemon/sample_recorder.hpp"
#include "aero2/daemon/telemetry_sender.hpp"
#include "aero2/system/system_config.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;

namespace {

config::SystemConfig load(const std::string& text) {
  return config::load_system_config_string(text, "/tmp/t.yaml");
}

std::string config_error(const std::string& text) {
  try {
    load(text);
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

rt::TickRecord record(std::uint64_t seq) {
  rt::TickRecord r;
  r.seq = seq;
  r.sample.tick = seq;
  r.sample.time_s = static_cast<double>(seq) * 0.002;
  r.sample.pitch_rad = 0.1;
  r.sample.voltage = 1.5;
  r.sample.truth_pitch_rad = std::numeric_limits<double>::quiet_NaN();
  r.wakeup_latency_us = 12.5F;
  return r;
}

}  // namespace

TEST_CASE("daemon configuration sections: defaults and errors naming file and line and key",
          "[daemon][config]") {
  const auto c = load("");
  CHECK(c.daemon.rt.priority == 80);
  CHECK_FALSE(c.daemon.rt.require);
  CHECK(c.daemon.telemetry.host == "127.0.0.1");
  CHECK(c.daemon.telemetry.port == 9870);
  CHECK(c.daemon.telemetry.decimation == 1);
  CHECK(c.daemon.control_socket.mode == 0660);
  CHECK(c.daemon.record.path.empty());
  const auto full = load(
      "rt: {priority: 90, cpu: 1, require: true}\ntelemetry: {port: 9000, decimation: 5}\n"
      "control_socket: {path: /tmp/x.sock, mode: \"0600\"}\nrecord: {path: r.bin, format: binary}\n");
  CHECK(full.daemon.rt.cpu == 1);
  CHECK(full.daemon.telemetry.decimation == 5);
  CHECK(full.daemon.control_socket.mode == 0600);
  CHECK(full.daemon.record.path == "/tmp/r.bin");  // relative to the config file
  CHECK(full.daemon.record.format == daemon::RecordFormat::binary);

  CHECK(config_error("telemetry:\n  prot: 1\n") == "/tmp/t.yaml:2:3: telemetry.prot: unknown key");
  CHECK(config_error("telemetry: {port: 70000}\n").find("telemetry.port: must be within [1, 65535]") !=
        std::string::npos);
  CHECK(config_error("telemetry: {decimation: 0}\n").find("telemetry.decimation") != std::string::npos);
  CHECK(config_error("control_socket: {mode: \"999\"}\n").find("control_socket.mode: expected an octal") !=
        std::string::npos);
  CHECK(config_error("control_socket: {mode: \"0066\"}\n").find("owner must be able") != std::string::npos);
  CHECK(config_error("control_socket: {max_reference_deg: 70}\n").find("below the soft limit") !=
        std::string::npos);
  CHECK(config_error("rt: {priority: 0, require: true}\n").find("rt.priority: must be 1..99") !=
        std::string::npos);
  CHECK(config_error("rt: {priority: 120}\n").find("rt.priority") != std::string::npos);
  CHECK(config_error("record: {format: xml}\n").find("record.format: must be one of csv, binary") !=
        std::string::npos);
  CHECK(config_error("daemon: {start_profile: nope}\n").find("daemon.start_profile") != std::string::npos);

  std::string host;
  int port = 0;
  daemon::parse_host_port("10.0.0.2:9870", host, port);
  CHECK((host == "10.0.0.2" && port == 9870));
  daemon::parse_host_port("[::1]:5000", host, port);
  CHECK((host == "::1" && port == 5000));
  CHECK_THROWS_AS(daemon::parse_host_port("localhost", host, port), std::invalid_argument);
  CHECK_THROWS_AS(daemon::parse_host_port("h:0", host, port), std::invalid_argument);
  CHECK_THROWS_AS(daemon::parse_host_port("h:12x", host, port), std::invalid_argument);
}

TEST_CASE("telemetry datagrams are valid PlotJuggler JSON and never contain NaN", "[daemon]") {
  daemon::TelemetryItem item;
  item.record = record(42);
  item.seq = 7;
  item.amplifiers = true;
  const std::vector<std::string> names{"lqi", "mpc"};
  char buf[1536];
  const std::size_t n = daemon::encode_telemetry(item, names, buf, sizeof buf);
  REQUIRE(n > 0);
  const auto j = nlohmann::json::parse(std::string_view(buf, n), nullptr, false);
  REQUIRE_FALSE(j.is_discarded());
  CHECK(j.at("timestamp").get<double>() == Approx(0.084));
  const auto& a = j.at("aero2");
  CHECK(a.at("seq") == 7);
  CHECK(a.at("pitch_deg").get<double>() == Approx(0.1 * 180.0 / 3.141592653589793).margin(1e-4));
  CHECK(a.at("voltage").get<double>() == Approx(1.5));
  CHECK(a.at("controller") == "lqi");
  CHECK(a.at("amplifiers") == 1);
  CHECK(a.at("loop").at("seq") == 42);
  CHECK(a.at("loop").at("wakeup_latency_us").get<double>() == Approx(12.5));
  CHECK_FALSE(a.contains("truth_pitch_deg"));  // NaN on the bench: left out, never written as nan
  CHECK(daemon::encode_telemetry(item, names, buf, 100) == 0);  // too small: nothing half-written is sent
}

TEST_CASE("SampleRecorder writes the binary format and reports lost samples", "[daemon]") {
  test::TempDir dir;
  daemon::RecordParams p;
  p.path = dir.path() / "r.bin";
  p.format = daemon::RecordFormat::binary;
  p.queue_capacity = 256;
  daemon::SampleRecorder rec(p, {"lqi"}, 0.002);
  // The writer is not running yet: the queue fills (its capacity is at least 256), the rest is dropped.
  for (std::uint64_t i = 0; i < 1000; ++i) rec.offer(record(i));
  const std::uint64_t dropped = rec.status().queue_drops;
  const std::uint64_t queued = 1000 - dropped;
  CHECK(queued >= 256);
  REQUIRE(dropped > 0);
  rec.start();
  const auto t0 = std::chrono::steady_clock::now();
  while (rec.status().written < queued && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(10)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  CHECK_FALSE(rec.failed());  // no gap yet: the records written are consecutive
  rec.offer(record(1000));  // the next tick the loop produced: the ones dropped between are lost in the file
  rec.stop();
  const auto st = rec.status();
  CHECK(st.written == queued + 1);
  CHECK(st.lost == dropped);
  CHECK(rec.failed());
  const auto file = daemon::read_binary_recording(p.path);
  REQUIRE(file.records.size() == queued + 1);
  CHECK(file.controllers == std::vector<std::string>{"lqi"});
  CHECK(file.base_period_s == Approx(0.002));
  CHECK(file.records[queued - 1].seq == queued - 1);
  CHECK(file.records[queued].seq == 1000);
  CHECK(file.records[10].voltage == Approx(1.5));
  CHECK(file.records[10].wakeup_latency_us == Approx(12.5F));
  CHECK(std::isnan(file.records[10].truth_pitch_rad));
}

// Issue 25 item 7: record.directory stayed /var/lib/aero2/recordings when systemd's $STATE_DIRECTORY said
// otherwise; the run state followed it, the recordings did not.
TEST_CASE("record.directory follows $STATE_DIRECTORY like the run state", "[daemon]") {
  const char* old = std::getenv("STATE_DIRECTORY");
  const std::string saved = old != nullptr ? old : "";
  ::setenv("STATE_DIRECTORY", "/srv/bench-state:/var/lib/other", 1);
  const auto c = load("");
  CHECK(c.daemon.state_directory == "/srv/bench-state");
  CHECK(c.daemon.record.directory == "/srv/bench-state/recordings");
  ::unsetenv("STATE_DIRECTORY");
  CHECK(load("").daemon.record.directory == "/var/lib/aero2/recordings");
  CHECK(load("record: {directory: /data/rec}\n").daemon.record.directory == "/data/rec");
  if (old != nullptr) ::setenv("STATE_DIRECTORY", saved.c_str(), 1);
}
