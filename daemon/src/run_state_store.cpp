#include "aero2/daemon/run_state_store.hpp"

#include <time.h>
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <fstream>
#include <system_error>

#include "aero2/base/log.hpp"

namespace aero2::daemon {

std::string utc_now_iso8601() {
  const time_t now = ::time(nullptr);
  tm utc{};
  gmtime_r(&now, &utc);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%SZ", &utc);
  return text;
}

std::string RunStateStore::file_name(std::string_view control_socket) {
  std::string readable;
  for (const char c : control_socket) {
    const bool plain = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                       c == '.' || c == '_' || c == '-';
    if (c == '/') {
      if (!readable.empty()) readable += '-';
    } else {
      readable += plain ? c : '_';
    }
  }
  if (readable.size() > 100) readable.erase(0, readable.size() - 100);  // the end says most
  // FNV-1a of the whole path: "/tmp/a-b" and "/tmp/a/b" read alike but are two daemons.
  std::uint32_t hash = 2166136261U;
  for (const char c : control_socket) {
    hash ^= static_cast<unsigned char>(c);
    hash *= 16777619U;
  }
  char suffix[16];
  (void)std::snprintf(suffix, sizeof suffix, "-%08x", hash);
  return "last_run-" + readable + suffix + ".json";
}

RunStateStore::RunStateStore(std::filesystem::path directory, std::string_view control_socket)
    : directory_(std::move(directory)), path_(directory_ / file_name(control_socket)) {}

nlohmann::json RunStateStore::begin_run(const std::string& backend, const std::string& config_file) {
  nlohmann::json previous = nullptr;
  {
    std::ifstream in(path_);
    if (in) previous = nlohmann::json::parse(in, nullptr, /*allow_exceptions=*/false);
    if (previous.is_discarded() || !previous.is_object()) previous = nullptr;
  }
  current_ = {{"state", "running"},
              {"pid", static_cast<long>(::getpid())},
              {"started_at", utc_now_iso8601()},
              {"backend", backend},
              {"config", config_file},
              {"fault", nullptr}};
  write();
  return previous;
}

void RunStateStore::record_fault(const std::string& code, const std::string& message) {
  current_["fault"] = {{"code", code}, {"message", message}, {"at", utc_now_iso8601()}};
  write();
}

void RunStateStore::record_reset() {
  if (current_["fault"].is_object()) current_["fault"]["reset_at"] = utc_now_iso8601();
  write();
}

void RunStateStore::end_run(const std::string& cause, int exit_code) {
  current_["state"] = "stopped";
  current_["stopped_at"] = utc_now_iso8601();
  current_["stop_cause"] = cause;
  current_["exit_code"] = exit_code;
  write();
}

bool RunStateStore::ended_uncleanly(const nlohmann::json& previous) {
  return previous.is_object() && previous.value("state", "") == "running";
}

void RunStateStore::write() {
  std::error_code ec;
  std::filesystem::create_directories(directory_, ec);
  const auto tmp = path_.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << current_.dump(2) << '\n';
    out.flush();
    if (!out) {
      if (problem_.empty()) {
        problem_ = "cannot write " + tmp + " (daemon.state_directory): a restart will not know this run";
        spdlog::warn("{}", problem_);
      }
      return;
    }
  }
  std::filesystem::rename(tmp, path_, ec);
  if (ec && problem_.empty()) {
    problem_ = "cannot replace " + path_.string() + ": " + ec.message();
    spdlog::warn("{}", problem_);
  }
}

}  // namespace aero2::daemon
