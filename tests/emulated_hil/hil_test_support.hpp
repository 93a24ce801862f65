// Shared pieces of the aero2-backend tests: the emulated libhil's paths, scoped environment variables, bench
// configurations written to a temporary folder, and a parser for the emulator's call log.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace aero2::hil_test {

inline std::filesystem::path build_lib_dir() {
  return std::filesystem::path(AERO2_BIN_DIR).parent_path() / "lib";
}
inline std::filesystem::path emulated_hil_path() {
  return build_lib_dir() / "libhil_emulated.so";
}
inline std::filesystem::path incomplete_hil_path() {
  return build_lib_dir() / "libhil_incomplete.so";
}

// Sets environment variables for a scope and restores the previous values (the emulator reads them at
// hil_open). Every AERO2_HIL_EMU_* variable not given is cleared, so tests do not leak faults into each
// other.
class ScopedEnv {
 public:
  explicit ScopedEnv(std::vector<std::pair<std::string, std::string>> vars) {
    static const char* const kAll[] = {
        "AERO2_HIL_EMU_CONFIG", "AERO2_HIL_EMU_PERIOD_MS", "AERO2_HIL_EMU_LOG", "AERO2_HIL_EMU_LOG_READS",
        "AERO2_HIL_EMU_RESISTANCE_OHM", "AERO2_HIL_EMU_WATCHDOG_CLOCK", "AERO2_HIL_EMU_FAIL_OPEN",
        "AERO2_HIL_EMU_READ_ERROR_AFTER", "AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER",
        "AERO2_HIL_EMU_STUCK_ENCODER_AFTER", "AERO2_HIL_EMU_OVERCURRENT_AFTER", "AERO2_HIL_EMU_OVERCURRENT_A",
        "AERO2_HIL_EMU_UNPLUG_AFTER",
        // transaction timing and the board clock
        "AERO2_HIL_EMU_TRANSACTION_US", "AERO2_HIL_EMU_TRANSACTION_WAIT", "AERO2_HIL_EMU_BOARD_CLOCK_SCALE",
        "AERO2_HIL_EMU_WATCHDOG_EXPIRED_AT_OPEN",
        // commissioning's wiring faults and hand
        "AERO2_HIL_EMU_MOTOR1_REVERSED", "AERO2_HIL_EMU_ENCODER_REVERSED", "AERO2_HIL_EMU_RATE_SCALE",
        "AERO2_HIL_EMU_WATCHDOG_NEVER_EXPIRES", "AERO2_HIL_EMU_HAND_LIFT_FILE", "AERO2_HIL_EMU_HAND_LIFT_DEG",
        "AERO2_HIL_EMU_HAND_LIFT_S",
        // the board lock, the accelerometer, spikes, lag and refusals (issue 28)
        "AERO2_HIL_EMU_LOCK_NAME", "AERO2_HIL_EMU_REST_TILT_DEG", "AERO2_HIL_EMU_NO_ACCEL",
        "AERO2_HIL_EMU_CURRENT_SPIKE_AT", "AERO2_HIL_EMU_RATE_LAG_MS", "AERO2_HIL_EMU_EXPIRY_REFUSES_READS",
        "AERO2_HIL_EMU_NO_HIL_WRITE", "AERO2_HIL_EMU_NO_OTHER_EXPIRATION", "AERO2_HIL_EMU_CLEAR_FAILS"};
    for (const char* name : kAll) {
      bool given = false;
      for (const auto& v : vars) given = given || v.first == name;
      if (!given) vars.emplace_back(name, "");
    }
    for (const auto& [name, value] : vars) {
      const char* old = std::getenv(name.c_str());
      saved_.emplace_back(name, old != nullptr ? std::optional<std::string>(old) : std::nullopt);
      if (value.empty()) {
        unsetenv(name.c_str());
      } else {
        setenv(name.c_str(), value.c_str(), 1);
      }
    }
  }
  ~ScopedEnv() {
    for (const auto& [name, value] : saved_) {
      if (value) {
        setenv(name.c_str(), value->c_str(), 1);
      } else {
        unsetenv(name.c_str());
      }
    }
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  std::vector<std::pair<std::string, std::optional<std::string>>> saved_;
};

// A fresh folder under the system temp dir, removed at scope end.
class TempDir {
 public:
  explicit TempDir(const std::string& tag) {
    static int counter = 0;
    path_ = std::filesystem::temp_directory_path() /
            ("aero2_" + tag + "_" + std::to_string(getpid()) + "_" + std::to_string(counter++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// The bench configuration the tests use: the emulated libhil, 2880 counts/rev on both sides, no USB check.
// `extra_aero2` is appended inside the aero2: section (two-space indented lines), `backend` selects
// sim/aero2.
inline std::string bench_yaml(
    const std::string& backend, const std::string& extra_aero2 = "",
    const std::string& loop = "  base_period_ms: 2\n  voltage_limit: 24\n  pitch_limit_deg: 60\n") {
  std::ostringstream y;
  y << "backend: " << backend << "\n"
    << "loop:\n"
    << loop << "plant:\n  voltage_limit: 24\n  encoder_counts_per_rev: 2880\n  seed: 1\n"
    << "aero2:\n  library: " << emulated_hil_path().string() << "\n  pitch_counts_per_rev: 2880\n"
    << "  watchdog_timeout_ms: 100\n  usb:\n    check: false\n"
    << extra_aero2 << "controller: lqi\n";
  return y.str();
}

inline std::filesystem::path write_file(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
  return path;
}

// One line of the emulator's call log: "<seq> <t> <name> key=value ... rc=<rc>" or "<seq> <t> event <what>
// ...".
struct HilCall {
  long seq = 0;
  double t = 0.0;
  std::string name;  // hil_... or "event"
  std::string what;  // for events
  std::map<std::string, std::string> args;
  int rc = 0;
  bool ok() const { return rc >= 0; }
  std::string arg(const std::string& key) const {
    auto it = args.find(key);
    return it == args.end() ? std::string() : it->second;
  }
};

inline std::vector<HilCall> read_call_log(const std::filesystem::path& path) {
  std::vector<HilCall> calls;
  // The emulator may be writing a line while a test reads a running daemon's log: only whole lines count (a
  // torn "rc=" made std::stoi throw in CI, "arm ... needs a passed commissioning report").
  std::string text;
  {
    std::ifstream file(path);
    std::ostringstream all;
    all << file.rdbuf();
    text = all.str();
  }
  text.erase(text.find_last_of('\n') == std::string::npos ? 0 : text.find_last_of('\n') + 1);
  std::istringstream in(text);
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    HilCall c;
    ls >> c.seq >> c.t >> c.name;
    std::string tok;
    if (c.name == "event") ls >> c.what;
    while (ls >> tok) {
      const auto eq = tok.find('=');
      if (eq == std::string::npos) continue;
      c.args[tok.substr(0, eq)] = tok.substr(eq + 1);
    }
    if (c.args.count("rc") != 0) c.rc = std::stoi(c.args["rc"]);
    calls.push_back(std::move(c));
  }
  return calls;
}

inline std::vector<double> numbers_of(const std::string& list) {
  std::vector<double> v;
  std::stringstream ss(list);
  std::string item;
  while (std::getline(ss, item, ',')) v.push_back(std::stod(item));
  return v;
}

inline std::size_t index_of_last(const std::vector<HilCall>& calls, const std::string& name,
                                 bool ok_only = true) {
  for (std::size_t i = calls.size(); i-- > 0;) {
    if (calls[i].name == name && (!ok_only || calls[i].ok())) return i;
  }
  return calls.size();
}

inline bool all_zero(const std::string& list) {
  for (double v : numbers_of(list)) {
    if (v != 0.0) return false;
  }
  return true;
}

// "" when the start of the log is Quanser's safe order; otherwise what is wrong.
inline std::string check_safe_start(const std::vector<HilCall>& calls) {
  std::size_t open = calls.size(), enable = calls.size(), wd_start = calls.size(), zeroed = calls.size();
  bool zero_volts_written = false, analog_exp = false, digital_exp = false, other_exp = false;
  for (std::size_t i = 0; i < calls.size(); ++i) {
    const auto& c = calls[i];
    if (c.name == "hil_open" && c.ok() && open == calls.size()) open = i;
    if (enable != calls.size()) break;
    if (c.name == "hil_write_analog" && c.ok()) {
      if (!all_zero(c.arg("v"))) return "a non-zero voltage was written before the amplifiers were enabled";
      zero_volts_written = true;
    }
    if (c.name == "hil_set_encoder_counts" && c.ok() && all_zero(c.arg("v"))) zeroed = i;
    if (c.name == "hil_watchdog_set_analog_expiration_state" && c.ok()) analog_exp = all_zero(c.arg("v"));
    if (c.name == "hil_watchdog_set_digital_expiration_state" && c.ok()) digital_exp = all_zero(c.arg("v"));
    if (c.name == "hil_watchdog_set_other_expiration_state" && c.ok())
      other_exp = c.arg("v").rfind("1.0", 0) == 0;
    if (c.name == "hil_watchdog_start" && c.ok()) {
      if (!(analog_exp && digital_exp && other_exp))
        return "the watchdog started before its expiration states";
      wd_start = i;
    }
    if (c.name == "hil_write_digital" && c.ok() && !all_zero(c.arg("v"))) enable = i;
  }
  if (open == calls.size()) return "no hil_open";
  if (enable == calls.size()) return "the amplifiers were never enabled";
  if (!zero_volts_written) return "the amplifiers were enabled before 0 V was written";
  if (zeroed > enable) return "the encoders were not zeroed before the amplifiers were enabled";
  if (wd_start > enable) return "the watchdog was not running when the amplifiers were enabled";
  return "";
}

// "" when the log ends in the safe state: last writes 0 V then amplifiers off, LED red, watchdog stopped and
// cleared, board closed in that state. device_gone: the device stopped answering (unplugged), so the writes
// can only be attempted and the board's own watchdog (expiring to 0 V, amplifiers off) is what acts.
inline std::string check_safe_end(const std::vector<HilCall>& calls, bool device_gone = false) {
  const std::size_t close = index_of_last(calls, "hil_close");
  if (close == calls.size()) return "the board was not closed";
  const auto& c = calls[close];
  if (!device_gone) {
    if (!all_zero(c.arg("ao"))) return "closed with non-zero voltages " + c.arg("ao");
    if (!all_zero(c.arg("do"))) return "closed with amplifiers enabled " + c.arg("do");
    if (c.arg("led").rfind("1.0", 0) != 0 || c.arg("wd_running") != "0")
      return "closed without LED red/watchdog stop";
  }
  const std::size_t last_analog = index_of_last(calls, "hil_write_analog", !device_gone);
  const std::size_t last_digital = index_of_last(calls, "hil_write_digital", !device_gone);
  if (last_analog == calls.size() || last_digital == calls.size()) return "no successful writes";
  if (!all_zero(calls[last_analog].arg("v"))) return "the last voltage written was not 0 V";
  if (!all_zero(calls[last_digital].arg("v"))) return "the last amplifier write was not 'off'";
  if (last_digital < last_analog) return "the amplifiers were switched off before the last 0 V write";
  const std::size_t stop = index_of_last(calls, "hil_watchdog_stop");
  // Not ok_only: clearing a watchdog that has not expired returns "nothing to clear", which is expected.
  const std::size_t clear = index_of_last(calls, "hil_watchdog_clear", false);
  if (stop == calls.size() || clear == calls.size() || stop > close || clear > close)
    return "no watchdog stop/clear";
  return "";
}

// Emulated time from the fault's event (or the given time) to the write that switched the amplifiers off.
inline double safe_stop_delay(const std::vector<HilCall>& calls, double fault_time) {
  const std::size_t off = index_of_last(calls, "hil_write_digital", false);
  return calls[off].t - fault_time;
}

inline const HilCall* find_event(const std::vector<HilCall>& calls, const std::string& what) {
  for (const auto& c : calls) {
    if (c.name == "event" && c.what == what) return &c;
  }
  return nullptr;
}

}  // namespace aero2::hil_test
