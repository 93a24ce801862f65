// PlantService's side of the control socket: each command of the table (control_commands.hpp) and its
// handler. Runs on the control socket's thread, under lifecycle_mutex_ (handle()).
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "aero2/daemon/control_commands.hpp"
#include "aero2/daemon/plant_service.hpp"
#include "aero2/system/profile_file.hpp"

namespace aero2::daemon {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

bool safe_file_name(const std::string& name) {
  if (name.empty() || name.size() > 128 || name.front() == '.') return false;
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string joined(const std::vector<std::string>& names) {
  std::string list;
  for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
  return list;
}

}  // namespace

nlohmann::json PlantService::handle(const nlohmann::json& request, AppliedCheck& applied) noexcept {
  pending_check_ = nullptr;
  try {
    const std::lock_guard lock(lifecycle_mutex_);
    nlohmann::json reply = handle_checked(request);
    applied = std::move(pending_check_);
    return reply;
  } catch (const std::exception& e) {
    return error_reply(std::string("internal error: ") + e.what());
  }
}

// Requests take effect at the next tick. The reply waits for it without blocking the server thread: the
// server asks `applied` again each round (≤ 1 ms apart, ≤ 100 ms) and then sends the reply with "applied",
// so that a reply, and any status after it, shows the change.
void PlantService::reply_when_applied(AppliedCheck applied) {
  // The check runs later on the server thread, outside handle(): it reads runner_, which a `reset` or the
  // first `arm` on a physical backend replaces under lifecycle_mutex_. Take the lock without waiting; when
  // the main thread holds it (a loop restart), the request is simply not applied yet and asked again.
  pending_check_ = [this, check = std::move(applied)](std::string& refusal) {
    const std::unique_lock lock(lifecycle_mutex_, std::try_to_lock);
    return lock.owns_lock() && check(refusal);
  };
}

nlohmann::json PlantService::handle_checked(const nlohmann::json& request) {
  std::string error;
  const CommandSpec* spec = check_command(request, error);
  if (spec == nullptr) return error_reply(error);
  if (spec->command == Command::status) return status_json(snapshot());
  if (!spec->after_stop && stop_requested_.load()) return error_reply("stopping: command refused");
  if (!spec->during_commission && commissioning_) {
    return error_reply("commissioning in progress: `" + std::string(spec->name) +
                       "` refused until it finishes or is aborted");
  }
  error = check_fields(*spec, request);
  if (!error.empty()) return error_reply(error);
  switch (spec->command) {
    case Command::status:
      break;  // answered above
    case Command::set_reference:
      return set_reference(request.at("deg").get<double>());
    case Command::run_profile:
      return run_profile(request.at("name").get<std::string>());
    case Command::select:
      return select(request.at("controller").get<std::string>(), request.value("force", false));
    case Command::commission:
      return commission(request.at("step").get<std::string>());
    case Command::reset:
      return reset_fault();
    case Command::arm:
      return arm(true, request.value("force", false));
    case Command::disarm:
      return arm(false, false);
    case Command::stop:
      return stop();
    case Command::record:
      return record(request.at("file").get<std::string>(), request.value("format", std::string("csv")));
    case Command::record_stop:
      return record_stop();
    case Command::identify:
      return identify(request.value("plan", std::string()));
  }
  return error_reply("unknown command '" + std::string(spec->name) + "'");
}

nlohmann::json PlantService::set_reference(double deg) {
  const double limit = params_.control_socket.max_reference_deg;
  if (!std::isfinite(deg) || std::abs(deg) > limit) {
    char text[64];
    (void)std::snprintf(text, sizeof text, "reference must be within ±%g deg", limit);
    return error_reply(text);
  }
  if (!reference_->request_constant(deg * kDeg)) return error_reply("busy: too many pending requests");
  reply_when_applied(
      [this, deg](std::string&) { return runner_->latest().sample.reference_rad == deg * kDeg; });
  return {{"ok", true}, {"reference_deg", deg}, {"applied", false}};
}

nlohmann::json PlantService::run_profile(const std::string& name) {
  // A client names a preallocated profile, never a file: a path is refused before any lookup.
  if (!config::valid_profile_name(name)) {
    return error_reply(
        "'" + name.substr(0, 80) +
        "' is not a profile name: a profile is named, never a path (1 to 64 of A-Z a-z 0-9 _ . "
        "+ -, not starting with '.')");
  }
  const auto index = reference_->find(name);
  if (!index) {
    std::vector<std::string> names;
    for (const auto& p : reference_->profiles()) names.push_back(p.name());
    return error_reply("unknown profile '" + name + "' (profiles: " + joined(names) + ")");
  }
  if (!reference_->request_profile(*index)) return error_reply("busy: too many pending requests");
  const int wanted = static_cast<int>(*index);
  reply_when_applied([this, wanted](std::string&) { return reference_->status().profile == wanted; });
  return {{"ok", true},
          {"profile", reference_->profiles()[*index].name()},
          {"duration_s", reference_->profiles()[*index].duration_s()},
          {"applied", false}};
}

nlohmann::json PlantService::select(const std::string& name, bool forced) {
  const auto slot = controllers_.slot_of(name);
  if (!slot) {
    // A registered controller this configuration leaves out says why, as status does.
    for (const auto& left : controllers_.left_out) {
      if (left.name == name) {
        return error_reply("controller '" + name + "': " + left.reason +
                           " (available: " + joined(controllers_.names) + ")");
      }
    }
    return error_reply("unknown controller '" + name + "' (available: " + joined(controllers_.names) + ")");
  }
  if (identify_ != nullptr && *slot == identify_slot_) {
    return error_reply(
        "identify is the identification experiment: start it with {\"cmd\":\"identify\"} (aero2ctl "
        "identify)");
  }
  if (experiment_) {
    return error_reply("select refused: the identification experiment runs (plan " + experiment_->plan +
                       "); `aero2ctl disarm` ends it");
  }
  const ctl::Controller& c = *controllers_.slots[*slot];
  // A switch that is not bumpless moves the voltage at once (a mechanical shock on a real motor): on a
  // physical backend it happens only when the request says so. The slew limit applies either way.
  if (backend_->physical() && !c.bumpless() && !forced && runner_->latest().sample.controller_slot != *slot) {
    return error_reply("select " + name +
                       ": the switch is not bumpless (the voltage would jump); refused on a physical "
                       "backend unless the request has \"force\": true");
  }
  const std::uint32_t refusals_before = runner_->latest().sample.select_refusals;
  loop_->request_select(*slot);
  // The switch happens at the next tick; the reply says whether it took effect, or why the loop refused it
  // (the beam turning faster than loop.switch_max_rate_deg_s: ControlLoop's select guard).
  reply_when_applied([this, s = *slot, name, refusals_before](std::string& refusal) {
    const rt::Sample& latest = runner_->latest().sample;
    if (latest.controller_slot == s) return true;
    if (latest.select_refusals == refusals_before) return false;
    const bool braking = latest.refused_select_braking;
    const rt::LoopConfig& config = loop_->config();
    char text[320];
    (void)std::snprintf(
        text, sizeof text,
        "select %s refused: the beam turns at %.0f deg/s%s, faster than the %.0f deg/s at which "
        "a controller may take over (loop.%s); ask again when it is slower",
        name.c_str(), std::abs(latest.refused_select_rate_rad_s) / kDeg,
        braking ? " braked at the voltage limit" : "",
        (braking ? config.switch_max_braking_rate_rad_s : config.switch_max_rate_rad_s) / kDeg,
        braking ? "switch_max_braking_rate_deg_s" : "switch_max_rate_deg_s");
    refusal = text;
    return true;
  });
  return {{"ok", true}, {"controller", name}, {"bumpless", c.bumpless()}, {"applied", false}};
}

nlohmann::json PlantService::arm(bool arm, bool forced) {
  if (latched_) {
    return error_reply(
        "faulted (" + latched_fault_.value("code", std::string("?")) + ": " +
        latched_fault_.value("message", std::string()) +
        "): the fault is latched; check the bench, then `aero2ctl reset`, then `aero2ctl arm`");
  }
  if (runner_->latest().sample.state == rt::LoopState::faulted)
    return error_reply("faulted: the loop cannot be armed");
  // Nothing moves on a bench that has not been commissioned with this very configuration (docs/bench.md
  // §11): the report is keyed by the file's hash, so an edited file needs a new one.
  // Only a backend that can be commissioned (aero2; the CAN backend has no commissioning) is gated.
  const bool commissionable = dynamic_cast<hal::CommissioningAccess*>(&backend_->inner()) != nullptr;
  const bool commissioned =
      commissioning_report_.is_object() && commissioning_report_.value("matches", false);
  if (arm && physical_ && commissionable && !commissioned) {
    const std::string looked = commissioning_report_.is_object()
                                   ? commissioning_report_.value("path", std::string("?"))
                                   : std::string("(the configuration could not be hashed)");
    if (!forced) {
      return error_reply("arm refused: no passed commissioning report for this configuration (looked for " +
                         looked + "): run `aero2ctl commission` first, or arm with \"force\": true " +
                         "(aero2ctl arm --force) to run it uncommissioned");
    }
    const auto count = commissioning_report_.value("forced_arms", 0) + 1;
    commissioning_report_["forced_arms"] = count;
    commissioning_report_["last_forced_arm_at"] = utc_now_iso8601();
    spdlog::warn(
        "arm forced without a passed commissioning report for this configuration (looked for {}); "
        "forced arms so far: {}",
        looked, count);
  }
  if (arm) disarmed_cause_.clear();  // a person armed: whatever kept the start disarmed is answered
  // An experiment that ended with the loop gone (a fault) may have left `identify` selected: `arm` runs the
  // controller of before, never the plan again.
  if (arm && !experiment_ && identify_ != nullptr &&
      runner_->latest().sample.controller_slot == identify_slot_)
    loop_->request_select(selected_);
  // A physical backend starts with the amplifiers off: the first `arm` enables them (activate()).
  if (arm && physical_ && !backend_->amplifiers_enabled()) return arm_physical();
  loop_->request_arm(arm);
  return {{"ok", true}, {"state_requested", arm ? "armed" : "disarmed"}};
}

nlohmann::json PlantService::stop() {
  stop_requested_.store(true);
  // The loop's stop tick (0 V) is the next one: asked here directly, not via the main thread's wake-up.
  const std::uint64_t seen = runner_->latest().sample.tick;
  if (!stop_received_tick_) stop_received_tick_ = seen;
  runner_->request_stop();
  const std::uint64_t one = 1;
  (void)!::write(stop_fd_, &one, sizeof one);
  // The last tick the loop had published when the stop was taken: its stop tick follows it.
  return {{"ok", true}, {"stopping", true}, {"tick", seen}};
}

nlohmann::json PlantService::record(const std::string& file, const std::string& format) {
  if (experiment_) {
    return error_reply("record refused: the identification experiment records into " +
                       experiment_->recording + "; `aero2ctl disarm` ends it");
  }
  const auto& directory = recorder_->params().directory;
  if (!safe_file_name(file)) {
    return error_reply("record needs \"file\": a plain file name (letters, digits, . _ -) in " +
                       directory.string());
  }
  // The folder is the configuration's record.directory: a client names only the file. When it cannot be
  // made or written (a user's daemon and the packaged default /var/lib/aero2/recordings), say which key
  // moves it.
  std::string hint = " (the recording folder is record.directory in " + config_.file.string() + ": " +
                     directory.string() + "; make it writable for the daemon or set record.directory)";
  // The writer thread opens the file (a FIFO, a link, a slow disk never block this thread or the lock it
  // holds); the reply waits for its outcome without blocking, as a set_reference's waits for the loop.
  const std::uint64_t ticket =
      recorder_->request_begin(directory, file, format == "binary" ? RecordFormat::binary : RecordFormat::csv,
                               /*create_directory=*/true);
  if (ticket == 0) return error_reply("busy: the recorder has requests pending");
  pending_check_ = [recorder = recorder_.get(), ticket, hint = std::move(hint)](std::string& refusal) {
    const auto outcome = recorder->outcome(ticket);
    if (!outcome) return false;
    if (!outcome->empty()) refusal = *outcome + hint;
    return true;
  };
  return {{"ok", true}, {"path", (directory / file).string()}, {"applied", false}};
}

nlohmann::json PlantService::record_stop() {
  if (experiment_ && !stop_requested_.load()) {
    return error_reply("record_stop refused: the identification experiment records into " +
                       experiment_->recording + "; `aero2ctl disarm` ends it (and closes the recording)");
  }
  // The counts as the writer last published them (≤ 20 ms old); the file is closed once "applied" is true,
  // and status.record then has the final count.
  const auto r = recorder_->status();
  const std::uint64_t ticket = recorder_->request_end();
  if (ticket == 0) return error_reply("busy: the recorder has requests pending");
  pending_check_ = [recorder = recorder_.get(), ticket](std::string& refusal) {
    const auto outcome = recorder->outcome(ticket);
    if (!outcome) return false;
    refusal = *outcome;
    return true;
  };
  return {{"ok", true}, {"path", r.path}, {"written", r.written}, {"lost", r.lost}, {"applied", false}};
}

}  // namespace aero2::daemon
