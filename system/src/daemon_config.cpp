#include "aero2/system/daemon_config.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <stdexcept>

#include "aero2/rt/paper_profiles.hpp"
#include "aero2/system/profile_file.hpp"

namespace aero2::daemon {

const std::vector<std::string>& profile_names() {  // rt::paper_profiles() builds them
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& p : rt::paper_profiles()) n.push_back(p.name());
    return n;
  }();
  return names;
}

namespace {

rt::RealtimeParams parse_rt(const config::ConfigNode& node, const std::string& backend) {
  rt::RealtimeParams p;
  // hardware: the board's reader task paces the loop (docs/bench.md, "Hardware clock").
  const std::string clock = node.choice("clock", "real", {"real", "hardware"});
  p.clock = clock == "hardware" ? rt::LoopClock::hardware : rt::LoopClock::real;
  if (p.clock == rt::LoopClock::hardware && backend != "aero2") {
    node.fail("clock", "hardware needs backend: aero2 (its board's sample clock); backend " + backend +
                           " runs on rt.clock: real");
  }
  p.priority = static_cast<int>(node.integer_in("priority", p.priority, 0, 99));
  p.cpu = static_cast<int>(node.integer_in("cpu", p.cpu, -1, 1023));
  p.require = node.boolean("require", p.require);
  p.lock_memory = node.boolean("lock_memory", p.lock_memory);
  p.hold_dma_latency = node.boolean("dma_latency", p.hold_dma_latency);
  p.stack_bytes = static_cast<std::size_t>(node.integer_in("stack_kib", 512, 64, 65536)) * 1024;
  if (p.require && p.priority == 0) node.fail("priority", "must be 1..99 when rt.require is true");
  return p;
}

TelemetryParams parse_telemetry(const config::ConfigNode& node) {
  TelemetryParams p;
  p.enabled = node.boolean("enabled", p.enabled);
  p.host = node.string("host", p.host);
  if (p.host.empty()) node.fail("host", "must not be empty");
  p.port = static_cast<int>(node.integer_in("port", p.port, 1, 65535));
  p.decimation = static_cast<int>(node.integer_in("decimation", p.decimation, 1, 100000));
  p.queue_capacity = static_cast<int>(node.integer_in("queue_capacity", p.queue_capacity, 16, 1 << 20));
  return p;
}

ControlSocketParams parse_control_socket(const config::ConfigNode& node, double pitch_limit_deg) {
  ControlSocketParams p;
  const std::string path = node.string("path", p.path.string());
  if (path.empty()) node.fail("path", "must name a socket path");
  p.path = path;
  // sockaddr_un.sun_path holds 108 bytes including the terminating NUL.
  if (p.path.string().size() > 107)
    node.fail("path", "longer than the 107 bytes a Unix socket path may have");
  // The mode is a string of octal digits so that YAML 1.1/1.2 differences in reading 0660 do not matter.
  const std::string mode = node.string("mode", "0660");
  unsigned value = 0;
  const auto [end, ec] = std::from_chars(mode.data(), mode.data() + mode.size(), value, 8);
  if (ec != std::errc() || end != mode.data() + mode.size() || mode.empty() || value > 0777) {
    node.fail("mode", "expected an octal file mode such as \"0660\", got '" + mode + "'");
  }
  if ((value & 0600) != 0600) node.fail("mode", "the owner must be able to read and write the socket (0600)");
  p.mode = value;
  p.max_clients = static_cast<int>(node.integer_in("max_clients", p.max_clients, 1, 1024));
  p.max_request_bytes =
      static_cast<int>(node.integer_in("max_request_bytes", p.max_request_bytes, 256, 1 << 20));
  p.idle_timeout_s = node.number_in("idle_timeout_s", p.idle_timeout_s, 0.1, 86400.0);
  p.first_request_timeout_s =
      node.number_in("first_request_timeout_s", std::min(p.first_request_timeout_s, p.idle_timeout_s), 0.05,
                     p.idle_timeout_s);
  p.max_reference_deg = node.number_in("max_reference_deg", p.max_reference_deg, 0.0, 180.0);
  if (p.max_reference_deg >= pitch_limit_deg) {
    node.fail("max_reference_deg", "must be below the soft limit loop.pitch_limit_deg");
  }
  return p;
}

std::filesystem::path default_state_directory() {
  const char* env = std::getenv("STATE_DIRECTORY");  // systemd: StateDirectory=aero2 (may list several)
  if (env != nullptr && *env != '\0') {
    const std::string all(env);
    return all.substr(0, all.find(':'));
  }
  return "/var/lib/aero2";
}

RecordParams parse_record(const config::ConfigNode& node) {
  RecordParams p;
  // An empty path (the default) records nothing until the `record` command.
  if (!node.string("path", "").empty()) p.path = node.file("path", false);
  const std::string format = node.choice("format", "csv", {"csv", "binary"});
  p.format = format == "csv" ? RecordFormat::csv : RecordFormat::binary;
  // Beside the run state: under systemd's StateDirectory= wherever it points (issue 25 item 7: the default
  // stayed /var/lib/aero2/recordings when $STATE_DIRECTORY said otherwise).
  const std::string dir = node.string("directory", (default_state_directory() / "recordings").string());
  if (dir.empty()) node.fail("directory", "must name a folder");
  p.directory = dir;
  if (p.directory.is_relative()) p.directory = node.file_path().parent_path() / p.directory;
  p.queue_capacity = static_cast<int>(node.integer_in("queue_capacity", p.queue_capacity, 256, 1 << 22));
  return p;
}

MetricsParams parse_metrics(const config::ConfigNode& node) {
  MetricsParams p;
  p.allow_remote = node.boolean("allow_remote", false);
  if (!node.has("listen")) return p;  // off unless configured
  const std::string listen = node.string("listen");
  try {
    parse_host_port(listen, p.host, p.port);
  } catch (const std::invalid_argument& e) {
    node.fail("listen", e.what());
  }
  in6_addr any{};
  if (::inet_pton(AF_INET6, p.host.c_str(), &any) == 1) {
    // mg_check_feature(8) is 0 for Debian 12's libcivetweb 1.15: an IPv6 address could never be bound.
    node.fail("listen",
              "IPv6 is not available: the exposer's HTTP server (Debian's civetweb) is built without "
              "it; use an IPv4 address such as 127.0.0.1");
  }
  if (::inet_pton(AF_INET, p.host.c_str(), &any) != 1)
    node.fail("listen", "expected an IPv4 address literal such as 127.0.0.1, got '" + p.host + "'");
  if (!p.allow_remote && !is_loopback_address(p.host)) {
    node.fail("listen",
              "'" + p.host +
                  "' is not a loopback address: the endpoint would expose the bench to the network; "
                  "set metrics.allow_remote: true to allow it");
  }
  p.enabled = true;
  return p;
}

StartParams parse_start(const config::ConfigNode& node, double limit_deg, bool physical_backend,
                        const std::filesystem::path& profile_dir) {
  StartParams p;
  p.arm = node.boolean("arm_at_start", !physical_backend);
  p.profile = node.string("start_profile", "");
  if (!p.profile.empty()) {
    std::vector<std::string> names = profile_names();
    if (!profile_dir.empty()) {
      for (auto& n : config::profile_file_names(profile_dir)) names.push_back(std::move(n));
    }
    p.profile = node.choice("start_profile", "", names);
  }
  p.reference_deg = node.number_in("start_reference_deg", p.reference_deg, -limit_deg, limit_deg);
  return p;
}

CommissioningParams parse_commissioning(const config::ConfigNode& node) {
  CommissioningParams p;
  p.pulse_voltage = node.number_in("pulse_voltage", p.pulse_voltage, 0.5, 6.0);
  p.pulse_s = node.number_in("pulse_s", p.pulse_s, 0.05, 1.0);
  p.pitch_limit_deg = node.number_in("pitch_limit_deg", p.pitch_limit_deg, 0.5, 20.0);
  p.hand_timeout_s = node.number_in("hand_timeout_s", p.hand_timeout_s, 1.0, 600.0);
  p.hand_min_deg = node.number_in("hand_min_deg", p.hand_min_deg, 2.0, 45.0);
  p.min_response_deg = node.number_in("min_response_deg", p.min_response_deg, 0.05, 5.0);
  p.min_current_a = node.number_in("min_current_a", p.min_current_a, 0.001, 1.0);
  p.watchdog_voltage = node.number_in("watchdog_voltage", p.watchdog_voltage, 0.1, 6.0);
  if (p.watchdog_voltage > p.pulse_voltage) node.fail("watchdog_voltage", "must not exceed pulse_voltage");
  return p;
}

}  // namespace

DaemonParams parse_daemon_params(const config::ConfigNode& root, double pitch_limit_deg,
                                 bool physical_backend) {
  DaemonParams p;
  p.rt = parse_rt(root.child_or_empty("rt"), root.string("backend", "sim"));
  p.telemetry = parse_telemetry(root.child_or_empty("telemetry"));
  p.control_socket = parse_control_socket(root.child_or_empty("control_socket"), pitch_limit_deg);
  p.record = parse_record(root.child_or_empty("record"));
  p.metrics = parse_metrics(root.child_or_empty("metrics"));
  const config::ConfigNode daemon = root.child_or_empty("daemon");
  const std::string profile_dir = daemon.string("profile_dir", "");
  if (!profile_dir.empty()) {
    p.profile_dir = profile_dir;
    if (p.profile_dir.is_relative()) p.profile_dir = daemon.file_path().parent_path() / p.profile_dir;
    std::error_code ec;
    if (!std::filesystem::is_directory(p.profile_dir, ec))
      daemon.fail("profile_dir", "not a folder: " + p.profile_dir.string());
  }
  p.start = parse_start(daemon, p.control_socket.max_reference_deg, physical_backend, p.profile_dir);
  const std::string state = daemon.string("state_directory", "");
  p.state_directory = state.empty() ? default_state_directory() : std::filesystem::path(state);
  if (p.state_directory.is_relative())
    p.state_directory = daemon.file_path().parent_path() / p.state_directory;
  p.commissioning = parse_commissioning(root.child_or_empty("commissioning"));
  return p;
}

bool is_loopback_address(const std::string& host) {
  in_addr v4{};
  if (::inet_pton(AF_INET, host.c_str(), &v4) == 1) return (ntohl(v4.s_addr) >> 24) == 127;
  in6_addr v6{};
  return ::inet_pton(AF_INET6, host.c_str(), &v6) == 1 && IN6_IS_ADDR_LOOPBACK(&v6);
}

void parse_host_port(const std::string& text, std::string& host, int& port) {
  std::string h;
  std::string p;
  if (!text.empty() && text.front() == '[') {
    const auto close = text.find(']');
    if (close == std::string::npos || close + 1 >= text.size() || text[close + 1] != ':') {
      throw std::invalid_argument("expected [IPv6]:PORT, got '" + text + "'");
    }
    h = text.substr(1, close - 1);
    p = text.substr(close + 2);
  } else {
    const auto colon = text.rfind(':');
    if (colon == std::string::npos) throw std::invalid_argument("expected HOST:PORT, got '" + text + "'");
    h = text.substr(0, colon);
    p = text.substr(colon + 1);
  }
  int value = 0;
  const auto [end, ec] = std::from_chars(p.data(), p.data() + p.size(), value);
  if (h.empty() || p.empty() || ec != std::errc() || end != p.data() + p.size() || value < 1 ||
      value > 65535) {
    throw std::invalid_argument("expected HOST:PORT with a port 1..65535, got '" + text + "'");
  }
  host = h;
  port = value;
}

}  // namespace aero2::daemon
