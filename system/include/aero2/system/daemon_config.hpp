// The aero2d sections of the configuration file: `rt:`, `telemetry:`, `control_socket:`, `record:`,
// `metrics:` and `daemon:`. Parsed by config::load_system_config() for every process, so an error in them is
// found by aero2-eval as well as by aero2d, with file, line and key. Not real-time safe.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/rt/realtime_runner.hpp"

namespace aero2::daemon {

struct TelemetryParams {
  bool enabled = true;
  std::string host = "127.0.0.1";  // loopback by default: nothing leaves the machine unless configured
  int port = 9870;                 // PlotJuggler's UDP default
  int decimation = 1;              // one datagram every `decimation` base ticks
  int queue_capacity = 4096;       // records between the RT thread and the sender (8 s at 500 Hz)
};

struct ControlSocketParams {
  std::filesystem::path path = "/run/aero2/aero2d.sock";
  unsigned mode = 0660;  // file mode of the socket
  int max_clients = 16;
  int max_request_bytes = 4096;          // one request line, newline included
  double idle_timeout_s = 600.0;         // a client that sends nothing for this long is disconnected
  double first_request_timeout_s = 5.0;  // a client that has not sent one byte this long after connecting
  double max_reference_deg = 45.0;       // set_reference beyond ±this is refused
};

enum class RecordFormat : std::uint8_t { csv, binary };

struct RecordParams {
  std::filesystem::path path;  // empty: no recording at start
  RecordFormat format = RecordFormat::csv;
  // Where the `record` command writes; parse_record's default is $STATE_DIRECTORY/recordings, else this.
  std::filesystem::path directory = "/var/lib/aero2/recordings";
  int queue_capacity = 16384;  // records between the RT thread and the writer (32 s at 500 Hz)
};

struct StartParams {
  // Arm the loop at start. Default: true on the simulated bench, false on a physical backend (aero2, can):
  // nothing moves there until a person sends `arm`.
  bool arm = true;
  std::string profile;         // play this profile from the first tick ("" : hold the reference)
  double reference_deg = 0.0;  // the reference before any command
};

// The limits of commissioning (aero2ctl commission; docs/bench.md): its own, not the loop's.
struct CommissioningParams {
  double pulse_voltage = 3.0;     // every motor voltage of a pulse (and the watchdog test) is within ±this
  double pulse_s = 0.4;           // the pulse's first segment (+V); then −V for 2× this, +V for 1×
  double pitch_limit_deg = 10.0;  // a pulse is cut (braked) at a third of this; beyond it all of it: 0 V
  double hand_timeout_s = 20.0;   // how long the encoder step waits for the person's hand
  double hand_min_deg = 10.0;     // the hand move must reach this
  double min_response_deg = 0.3;  // a pulse's pitch change that counts as a response
  double min_current_a = 0.02;    // a pulsed motor's current must rise by this
  double watchdog_voltage = 1.0;  // held on both motors while the watchdog test stops reloading
};

// The Prometheus endpoint (docs/metrics.md). Off unless `metrics.listen` is set; a non-loopback address is
// refused unless `metrics.allow_remote: true` (the default must not expose the bench to the network).
struct MetricsParams {
  bool enabled = false;
  std::string host;  // an IPv4 literal (Debian 12 civetweb has no IPv6)
  int port = 9871;
  bool allow_remote = false;
};

// True for 127.0.0.0/8 and ::1 (literals only).
bool is_loopback_address(const std::string& host);

struct DaemonParams {
  rt::RealtimeParams rt;
  TelemetryParams telemetry;
  ControlSocketParams control_socket;
  RecordParams record;
  MetricsParams metrics;
  StartParams start;
  // Where aero2d keeps what must survive a restart: the last fault, the run marker that tells a crash from a
  // clean stop, and the commissioning reports. Default: $STATE_DIRECTORY (systemd's StateDirectory=), else
  // /var/lib/aero2. Key daemon.state_directory; relative to the configuration file's folder.
  std::filesystem::path state_directory;
  CommissioningParams commissioning;
  // daemon.profile_dir: a folder of reference profile files (.yaml, .yml, .csv; docs/evaluation.md) that
  // `run_profile` and daemon.start_profile may name by their file names without the extension, beside the
  // built-in ones. Loaded and checked when aero2d starts, before the loop runs; empty: none. Relative to the
  // configuration file's folder.
  std::filesystem::path profile_dir;
};

// Names of the built-in reference profiles the daemon preallocates (run_profile and daemon.start_profile
// accept these, and those of daemon.profile_dir).
const std::vector<std::string>& profile_names();

// Parses the daemon's sections from the top level of the file. pitch_limit_deg is the loop's soft limit
// (references must stay inside it); physical_backend selects the daemon.arm_at_start default. Throws
// config::ConfigError.
DaemonParams parse_daemon_params(const config::ConfigNode& root, double pitch_limit_deg,
                                 bool physical_backend);

// "HOST:PORT" or "[IPv6]:PORT" → host and port; throws std::invalid_argument with the reason.
void parse_host_port(const std::string& text, std::string& host, int& port);

}  // namespace aero2::daemon
