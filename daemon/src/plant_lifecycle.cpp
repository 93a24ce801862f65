// PlantService's lifecycle transitions after start-up, all on a stopped or ended loop thread and under
// lifecycle_mutex_: a fault latched on a physical backend, `reset`, the first `arm` (amplifiers on), and
// commissioning, each ending in a loop thread started again (restart_runner) or in the safe state. Each is a
// sequence of rt::LoopLifecycle's transitions (stop_realtime, deactivate, configure, activate,
// start_realtime); none is real-time safe.
#include <spdlog/spdlog.h>

#include <cmath>
#include <numbers>
#include <thread>

#include "aero2/daemon/plant_service.hpp"
#include "aero2/hal/aero2_backend.hpp"

namespace aero2::daemon {

void PlantService::log_configured() const {
  const auto* aero2 = dynamic_cast<const hal::Aero2Backend*>(&backend_->inner());
  if (aero2 == nullptr) return;
  if (*aero2->setup_warning() != '\0') spdlog::warn("{}", aero2->setup_warning());
  if (std::isfinite(aero2->level_rad())) {
    spdlog::info("aero2: level check: the beam rests {:+.2f} deg off level (accelerometer; limit {:.1f} deg)",
                 aero2->level_rad() * 180.0 / std::numbers::pi,
                 aero2->params().level_max_rad * 180.0 / std::numbers::pi);
  }
}

void PlantService::latch_fault(const std::string& code, const std::string& message) {
  // The loop's fault tick already wrote 0 V and deactivated the backend (amplifiers off, LED fault colour);
  // repeat it from here, now that the loop thread has ended, in case a write in that tick failed.
  lifecycle_->deactivate();
  latched_ = true;
  ++faults_by_cause_[code];
  latched_fault_ = {{"code", code}, {"message", message}, {"at", utc_now_iso8601()}};
  run_state_->record_fault(code, message);
  spdlog::critical("fault: {}: {}", code, message);
  spdlog::critical(
      "fault latched: 0 V, amplifiers off; the daemon stays up. Check the bench, then `aero2ctl reset` and "
      "`aero2ctl arm`");
  notifier_.status("FAULT LATCHED: " + code + ": " + message);
}

void PlantService::stop_runner_for_restart() {
  // Its stop tick commands 0 V; that tick's record is not the run's final one (on_tick).
  runner_restarting_.store(true, std::memory_order_release);
  (void)lifecycle_->stop_realtime();
  runner_restarting_.store(false, std::memory_order_release);
}

std::string PlantService::restart_runner(bool arm) {
  stop_runner_for_restart();
  const rt::TickRecord last = runner().latest();
  // No loop thread runs now: the next one's records continue these (on_tick).
  seq_offset_ += runner().stats().ticks.load();
  tick_offset_ += last.sample.tick + 1;
  // The new runner counts ticks from 0: restart any profile from a constant reference at the last value.
  (void)reference_->request_constant(last.sample.reference_rad);
  rt::TickSink* sinks[] = {this};
  try {
    (void)lifecycle_->start_realtime(*reference_, params_.rt, sinks, rt::RealtimeRunner::kNoStopTick,
                                     sample_clock(), arm);
  } catch (const std::exception& e) {
    return std::string("the loop could not start again: ") + e.what();
  }
  wait_for_first_tick();
  return "";
}

nlohmann::json PlantService::arm_physical() {
  // The loop thread stops (0 V), the amplifiers are enabled from this thread, and a new loop thread arms
  // at its first tick. On the Aero 2 the hardware watchdog keeps running: the gap is a few ms.
  stop_runner_for_restart();
  try {
    lifecycle_->activate();
  } catch (const std::exception& e) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
    return error_reply(std::string("arm: the amplifiers could not be enabled: ") + e.what() +
                       " (fault latched)");
  }
  const std::string problem = restart_runner(true);
  if (!problem.empty()) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), problem);
    return error_reply("arm: " + problem + " (fault latched)");
  }
  return {{"ok", true}, {"state_requested", "armed"}, {"amplifiers", backend_->amplifiers_enabled()}};
}

nlohmann::json PlantService::reset_fault() {
  if (!latched_)
    return error_reply("reset: no latched fault (state " +
                       std::string(rt::to_string(runner().latest().sample.state)) + ")");
  // configure() again: the board is reopened, 0 V, amplifiers off, the encoder zeroed (the beam must rest),
  // LED "armed", watchdog started, and a new loop. It restarts disarmed; `arm` then enables the amplifiers.
  try {
    lifecycle_->configure();
  } catch (const std::exception& e) {
    latched_fault_["reset_error"] = e.what();
    return error_reply(std::string("reset: the backend could not be configured: ") + e.what() +
                       " (still faulted)");
  }
  log_configured();
  const std::string problem = restart_runner(false);
  if (!problem.empty()) {
    latched_fault_["reset_error"] = problem;
    return error_reply("reset: " + problem + " (still faulted)");
  }
  const nlohmann::json cleared = latched_fault_;
  latched_ = false;
  latched_fault_ = nullptr;
  run_state_->record_reset();
  spdlog::warn("fault reset ({}): disarmed, amplifiers off; `arm` runs the controller",
               cleared.value("code", std::string("?")));
  return {{"ok", true}, {"state", "disarmed"}, {"cleared", cleared}};
}

nlohmann::json PlantService::commission(const std::string& step) {
  if (step == "begin") {
    if (commissioning_) return error_reply("commission: already in progress (finish or abort it)");
    auto* access = dynamic_cast<hal::CommissioningAccess*>(&backend_->inner());
    if (!physical_ || access == nullptr) {
      return error_reply("commission: needs the aero2 backend (this daemon runs '" +
                         std::string(backend_->name()) + "')");
    }
    if (latched_) return error_reply("commission: a fault is latched: `aero2ctl reset` first");
    // The loop thread stops (0 V); the backend is configured afresh: amplifiers off, encoder zeroed where
    // the beam rests, watchdog started. Commissioning's thread then drives it with its own limits.
    stop_runner_for_restart();
    lifecycle_->deactivate();
    try {
      lifecycle_->configure();
    } catch (const std::exception& e) {
      latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
      return error_reply(std::string("commission: the backend could not be configured: ") + e.what() +
                         " (fault latched)");
    }
    const bool opposed = config_.aero2.motor_mode == hal::MotorMode::opposed;
    commissioning_ = std::make_unique<CommissioningSession>(
        *backend_, *access, params_.commissioning, config_.loop.base_period_s, opposed, stop_requested_);
    commissioning_active_.store(true);
    spdlog::info("commissioning: loop stopped, own limits ±{:.1f} V, pitch ±{:.1f} deg",
                 params_.commissioning.pulse_voltage, params_.commissioning.pitch_limit_deg);
    nlohmann::json steps = nlohmann::json::array();
    for (const auto& s : commissioning_steps()) steps.push_back({{"name", s.name}, {"prompt", s.prompt}});
    const auto& c = params_.commissioning;
    return {{"ok", true},
            {"steps", steps},
            {"limits",
             {{"pulse_voltage", c.pulse_voltage},
              {"pitch_limit_deg", c.pitch_limit_deg},
              {"hand_timeout_s", c.hand_timeout_s},
              {"hand_min_deg", c.hand_min_deg}}}};
  }
  if (!commissioning_) return error_reply("commission: not in progress (send step \"begin\" first)");
  if (step == "abort") {
    const std::string problem = end_commissioning();
    if (!problem.empty()) return error_reply("commission: abort: " + problem + " (fault latched)");
    return {{"ok", true}, {"aborted", true}};
  }
  if (step == "finish") {
    const auto checks = commissioning_->results();
    const double vmax = commissioning_->max_abs_voltage();
    const double pmax = commissioning_->max_abs_pitch_deg();
    nlohmann::json reply = {{"ok", true}, {"max_abs_voltage", vmax}, {"max_abs_pitch_deg", pmax}};
    try {
      const auto path = write_commissioning_report(params_.state_directory, config_.file,
                                                   std::string(backend_->name()), config_.aero2.identifier,
                                                   checks, commissioning_->all_passed(), vmax, pmax);
      const bool passed =
          commissioning_report_matches(params_.state_directory, config::config_file_hash(config_.file));
      reply["report"] = path.string();
      reply["passed"] = passed;
      if (!commissioning_report_.is_object()) commissioning_report_ = nlohmann::json::object();
      commissioning_report_["path"] = path.string();  // forced_arms, if any, stay
      commissioning_report_["matches"] = passed;
    } catch (const std::exception& e) {
      reply = error_reply(std::string("commission: the report could not be written: ") + e.what());
    }
    nlohmann::json list = nlohmann::json::array();
    for (const auto& c : checks) list.push_back(to_json(c));
    reply["checks"] = list;
    const std::string problem = end_commissioning();
    if (!problem.empty()) return error_reply("commission: finish: " + problem + " (fault latched)");
    return reply;
  }
  try {
    const auto checks = commissioning_->run_step(step);
    nlohmann::json list = nlohmann::json::array();
    bool passed = !checks.empty();
    for (const auto& c : checks) {
      list.push_back(to_json(c));
      passed = passed && c.pass;
    }
    return {{"ok", true}, {"step", step}, {"passed", passed}, {"checks", list}};
  } catch (const std::invalid_argument& e) {
    std::string names;
    for (const auto& s : commissioning_steps()) names += std::string(names.empty() ? "" : ", ") + s.name;
    return error_reply(std::string("commission: ") + e.what() + " (steps: " + names + ", finish, abort)");
  } catch (const std::exception& e) {
    return error_reply(std::string("commission: ") + e.what());
  }
}

std::string PlantService::end_commissioning() {
  commissioning_.reset();  // its thread ends at 0 V
  commissioning_active_.store(false);
  lifecycle_->deactivate();  // amplifiers off
  try {
    // A fresh start and a new loop: the watchdog test may have left the watchdog expired.
    lifecycle_->configure();
  } catch (const std::exception& e) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
    return e.what();
  }
  const std::string problem = restart_runner(false);
  if (!problem.empty()) latch_fault(hal::to_string(hal::FaultCode::device_error), problem);
  spdlog::info("commissioning ended: loop restarted disarmed");
  return problem;
}

}  // namespace aero2::daemon
