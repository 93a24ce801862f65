// What aero2d remembers across restarts, in one small JSON file under the state directory
// (daemon.state_directory, systemd's StateDirectory=): whether the previous run ended with a clean stop, and
// the last fault it latched. A run marks the file "running" at start and "stopped" at a clean exit, so a run
// that finds "running" knows its predecessor crashed, hung (systemd's watchdog killed it) or was killed:
// on a physical backend such a start is always disarmed; on any backend its status shows the previous run and
// its fault (docs/daemon.md). Each daemon keeps its own file, keyed by its control socket.
//
// Writes go to a temporary file renamed over the old one (a crash mid-write leaves the previous version).
// An unwritable folder is a warning, never a reason not to start. Not real-time safe (main and control
// threads only).
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>

namespace aero2::daemon {

class RunStateStore {
 public:
  // The file of the daemon that owns `control_socket` (its instance: two daemons on one host never share a
  // socket): last_run-<socket path, '/' as '-'>-<hash of the path>.json, e.g.
  // last_run-run-aero2-aero2d.sock-8d3f2a1c.json. One file for all daemons let a second simulated daemon
  // read the first one's "running" and start disarmed (issue 25 item 1).
  static std::string file_name(std::string_view control_socket);

  RunStateStore(std::filesystem::path directory, std::string_view control_socket);

  // Reads what the previous run left (null when there was none, or the file is unreadable or not JSON),
  // then marks this run as running. Returns the previous record.
  nlohmann::json begin_run(const std::string& backend, const std::string& config_file);
  // A fault was latched (or ended the run): kept as "fault" with the time it happened.
  void record_fault(const std::string& code, const std::string& message);
  // The operator reset a latched fault: the fault stays recorded, with "reset_at".
  void record_reset();
  // A clean exit: the next run starts knowing this one stopped as asked.
  void end_run(const std::string& cause, int exit_code);

  // True when the previous record says its run never reached end_run().
  static bool ended_uncleanly(const nlohmann::json& previous);
  const std::filesystem::path& path() const noexcept { return path_; }
  // The first problem writing the file ("" when none): status reports it.
  const std::string& problem() const noexcept { return problem_; }

 private:
  void write();

  std::filesystem::path directory_;
  std::filesystem::path path_;
  nlohmann::json current_;
  std::string problem_;
};

// The current UTC time as ISO 8601 (2026-12-15T06:10:00Z).
std::string utc_now_iso8601();

}  // namespace aero2::daemon
