// PlantService's identification experiment (aero2ctl identify; docs/daemon.md "The identification
// experiment"): the `identify` command, the steps of a running experiment and its sidecar. Everything here
// runs under lifecycle_mutex_, on the control socket's thread (the command, its reply's check) or the main
// thread (every poll, and the exit path after the loop thread has ended). Nothing here runs on the loop
// thread: the loop only plays the plan through the `identify` controller
// (controllers/identification_controller.hpp).
//
// The end of an experiment is 0 V: the loop is disarmed (what `disarm` does), and the controller selected
// before it is selected again, so that the next `arm` runs that controller, not the plan. Not the previous
// controller holding the start pitch: the experiment exists because the model that controller is designed
// on may be wrong, and the beam at 0 V settles by itself where it rests.
#include <spdlog/spdlog.h>
#include <time.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>

#include "aero2/config/file_hash.hpp"
#include "aero2/daemon/control_commands.hpp"
#include "aero2/daemon/plant_service.hpp"

namespace aero2::daemon {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
// After the plan's last tick the recording goes on this long (the loop disarmed, 0 V): the recorder writes
// in batches (≤ 20 ms), and the fit sees the beam's first moments at 0 V.
constexpr auto kTail = std::chrono::milliseconds(500);

std::string compact_utc_now() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char text[32];
  (void)std::strftime(text, sizeof text, "%Y%m%dT%H%M%SZ", &tm);
  return text;
}

const char* phase_name(int phase) {
  static const char* names[] = {"opening the recording", "starting", "running", "ending", "closing"};
  return phase >= 0 && phase < 5 ? names[phase] : "?";
}

}  // namespace

nlohmann::json PlantService::identify(const std::string& requested) {
  if (experiment_) {
    return error_reply("identify: an experiment is running (plan " + experiment_->plan +
                       "): `aero2ctl disarm` ends it");
  }
  if (identify_ == nullptr) {
    for (const auto& left : controllers_.left_out) {
      if (left.name == "identify") return error_reply("identify: not available: " + left.reason);
    }
    return error_reply("identify: not available in this daemon");
  }
  const auto& plans = config_.section<ctl::IdentifySettings>("identify").plans;
  const std::string name = requested.empty() ? plans.default_plan : requested;
  const auto index = plans.find(name);
  if (!index) {
    std::string list;
    for (const auto& p : plans.plans) list += (list.empty() ? "" : ", ") + p.name;
    return error_reply("identify: unknown plan '" + name + "' (plans: " + (list.empty() ? "none" : list) +
                       "; identification.plans in " + config_.file.string() + ")");
  }
  if (latched_) {
    return error_reply("identify refused: a fault is latched (" +
                       latched_fault_.value("code", std::string("?")) +
                       "): check the bench, then `aero2ctl reset` and `aero2ctl arm`");
  }
  const rt::Sample latest = runner_->latest().sample;
  if (latest.state == rt::LoopState::faulted || runner_->finished())
    return error_reply("identify refused: the loop is faulted");
  // Nothing moves on a physical bench unless a person armed it: the experiment runs on an armed loop only.
  if (physical_ && latest.state != rt::LoopState::armed) {
    return error_reply(
        "identify refused: the " + std::string(backend_->name()) +
        " backend is disarmed; a person at the bench arms it (`aero2ctl arm`), then starts the "
        "experiment");
  }
  const auto rec = recorder_->status();
  if (rec.active) {
    return error_reply(
        "identify refused: the recording " + rec.path +
        " is running; `aero2ctl record-stop` first (the experiment records into a file of its own)");
  }
  const auto& directory = recorder_->params().directory;
  std::string file = "identify-" + compact_utc_now() + ".csv";
  std::error_code ec;
  for (int n = 2; std::filesystem::exists(directory / file, ec) && n < 100; ++n)
    file = "identify-" + compact_utc_now() + "-" + std::to_string(n) + ".csv";
  const std::uint64_t ticket = recorder_->request_begin(directory, file, RecordFormat::csv, true);
  if (ticket == 0) return error_reply("busy: the recorder has requests pending");
  identify_->choose_plan(*index);
  Experiment e;
  e.plan = name;
  e.plan_index = *index;
  e.recording = file;
  e.directory = directory;
  e.started_at = utc_now_iso8601();
  e.ticket = ticket;
  e.previous_slot = latest.controller_slot;
  experiment_ = std::move(e);
  spdlog::info("identify: plan {} ({:.1f} s), recording {}", name, identify_->plan(*index).duration_s(),
               (directory / file).string());
  // The reply waits (without blocking) until the plan plays, or says why it did not start.
  pending_check_ = [this](std::string& refusal) {
    const std::unique_lock lock(lifecycle_mutex_, std::try_to_lock);
    if (!lock.owns_lock()) return false;
    advance_experiment();
    if (experiment_) return experiment_->phase >= Experiment::Phase::running;
    if (last_experiment_.value("ended", std::string()) == "refused")
      refusal = last_experiment_.value("error", std::string("identify refused"));
    return true;
  };
  const auto& plan = identify_->plan(*index);
  return {{"ok", true},
          {"plan", name},
          {"duration_s", plan.duration_s()},
          {"recording", (directory / file).string()},
          {"sidecar", (directory / file).string() + ".ident.json"},
          {"applied", false}};
}

void PlantService::advance_experiment() {
  // Once the daemon stops, the exit path ends the experiment (conclude_experiment_at_exit): the loop's
  // stop tick is not a fault.
  if (!experiment_ || stop_requested_.load()) return;
  using Phase = Experiment::Phase;
  Experiment& e = *experiment_;
  const rt::Sample latest = runner_->latest().sample;
  const bool loop_alive = !latched_ && !runner_->finished() && latest.state != rt::LoopState::faulted;
  const auto loop_fault = [&] {
    if (latched_)
      return latched_fault_.value("code", std::string("?")) + ": " +
             latched_fault_.value("message", std::string());
    return std::string(hal::to_string(loop_->fault().code)) + ": " + loop_->fault().message();
  };
  // Before the plan plays: a refusal closes the recording (no sidecar: there is no experiment in it).
  const auto refuse = [&](const std::string& why) {
    (void)recorder_->request_end();
    last_experiment_ = {{"plan", e.plan}, {"ended", "refused"}, {"error", why}};
    spdlog::warn("identify: {}", why);
    experiment_.reset();
  };
  if (e.phase == Phase::opening) {
    const auto outcome = recorder_->outcome(e.ticket);
    if (!outcome) return;
    if (!outcome->empty()) return refuse("the recording could not be opened: " + *outcome);
    if (!loop_alive) return refuse("the loop faulted (" + loop_fault() + ")");
    if (physical_ && latest.state != rt::LoopState::armed) return refuse("the bench was disarmed");
    e.select_refusals = latest.select_refusals;
    e.safety_before = loop_->safety_interventions(identify_slot_);
    e.first_tick = latest.tick;  // the runner's own tick: the plan starts after it
    loop_->request_select(identify_slot_);
    if (latest.state == rt::LoopState::disarmed) loop_->request_arm(true);  // the simulated plant only
    e.phase = Phase::starting;
    return;
  }
  if (e.phase == Phase::starting) {
    const auto p = identify_->progress();
    if (!loop_alive) return end_experiment("fault", loop_fault(), false);
    if (latest.select_refusals != e.select_refusals) {
      char text[200];
      (void)std::snprintf(
          text, sizeof text,
          "identify refused: the beam turns at %.0f deg/s, faster than a controller may take over "
          "(loop.switch_max_rate_deg_s); start it when the beam is slower",
          std::abs(latest.refused_select_rate_rad_s) / kDeg);
      return refuse(text);
    }
    const bool started = latest.controller_slot == identify_slot_ && latest.state == rt::LoopState::armed &&
                         p.plan == static_cast<int>(e.plan_index) && p.start_tick > e.first_tick &&
                         p.played > 0;
    if (!started) return;
    e.first_tick = p.start_tick + tick_offset_;
    e.played = p.played;
    e.phase = Phase::running;
  }
  if (e.phase == Phase::running) {
    const auto p = identify_->progress();
    e.played = p.played;
    if (!loop_alive) return end_experiment("fault", loop_fault(), false);
    if (p.finished) return end_experiment("completed", "", true);
    if (latest.state != rt::LoopState::armed || latest.controller_slot != identify_slot_)
      return end_experiment("stopped", "", true);
    return;
  }
  if (e.phase == Phase::tail) {
    // Disarmed now: select the controller of before (unguarded while disarmed), so `arm` runs it again.
    if (loop_alive && latest.state != rt::LoopState::armed && latest.controller_slot == identify_slot_)
      loop_->request_select(e.previous_slot);
    if (std::chrono::steady_clock::now() < e.tail_until) return;
    e.ticket = recorder_->request_end();
    if (e.ticket == 0) return;  // the recorder is busy: again at the next poll
    e.phase = Phase::closing;
  }
  if (e.phase == Phase::closing) {
    const auto outcome = recorder_->outcome(e.ticket);
    if (!outcome) return;
    conclude_experiment(*outcome);
  }
}

void PlantService::conclude_experiment(const std::string& recording_error) {
  const Experiment& e = *experiment_;
  last_experiment_ = {{"plan", e.plan},
                      {"ended", e.ended},
                      {"fault", e.fault},
                      {"recording", (e.directory / e.recording).string()},
                      {"first_tick", e.first_tick},
                      {"last_tick", e.last_tick},
                      {"safety_interventions", e.safety_before}};
  if (!recording_error.empty()) last_experiment_["recording_error"] = recording_error;
  try {
    last_experiment_["sidecar"] = write_experiment_sidecar().string();
    spdlog::info("identify: plan {} {}; {} and its sidecar written", e.plan, e.ended,
                 (e.directory / e.recording).string());
  } catch (const std::exception& err) {
    last_experiment_["error"] = std::string("the sidecar could not be written: ") + err.what();
    spdlog::error("identify: {}", last_experiment_["error"].get<std::string>());
  }
  experiment_.reset();
}

void PlantService::conclude_experiment_at_exit() {
  if (!experiment_) return;
  using Phase = Experiment::Phase;
  Experiment& e = *experiment_;
  const bool faulted = loop_->state() == rt::LoopState::faulted;
  const std::string fault =
      faulted ? std::string(hal::to_string(loop_->fault().code)) + ": " + loop_->fault().message() : "";
  const auto p = identify_->progress();
  if (e.phase == Phase::starting && p.plan == static_cast<int>(e.plan_index) && p.start_tick > e.first_tick &&
      p.played > 0) {
    e.first_tick = p.start_tick + tick_offset_;
    e.phase = Phase::running;
  }
  if (e.phase == Phase::opening || e.phase == Phase::starting) {
    last_experiment_ = {
        {"plan", e.plan}, {"ended", "refused"}, {"error", "the daemon stopped before the plan started"}};
    experiment_.reset();
    return;
  }
  if (e.phase == Phase::running) {
    e.played = p.played;
    end_experiment(p.finished ? "completed" : faulted ? "fault" : "stopped", fault, false);
  }
  // The recorder has stopped: the recording is closed, whole.
  const auto rec = recorder_->status();
  conclude_experiment(rec.error);
}

void PlantService::end_experiment(const std::string& ended, const std::string& fault, bool loop_alive) {
  Experiment& e = *experiment_;
  e.ended = ended;
  e.fault = fault;
  e.last_tick = e.first_tick + (e.played > 0 ? e.played - 1 : 0);
  const std::uint64_t safety = loop_->safety_interventions(identify_slot_);
  e.safety_before = safety >= e.safety_before ? safety - e.safety_before : 0;  // from here on: the count
  if (loop_alive) loop_->request_arm(false);                                   // 0 V from the next tick
  e.phase = Experiment::Phase::tail;
  e.tail_until = std::chrono::steady_clock::now() + (loop_alive ? kTail : std::chrono::milliseconds(0));
  if (ended == "fault") spdlog::error("identify: plan {} ended by a fault: {}", e.plan, fault);
}

std::filesystem::path PlantService::write_experiment_sidecar() {
  const Experiment& e = *experiment_;
  const ctl::ExcitationPlan& plan = identify_->plan(e.plan_index);
  const ctl::ExcitationSpec& s = plan.spec();
  nlohmann::json excitation = {{"kind", ctl::to_string(s.kind)},
                               {"name", s.name},
                               {"settle_s", s.settle_s},
                               {"duration_s", plan.duration_s()}};
  switch (s.kind) {
    case ctl::ExcitationKind::steps:
      excitation["levels_v"] = s.levels_v;
      excitation["durations_s"] = s.durations_s;
      break;
    case ctl::ExcitationKind::prbs:
      excitation["amplitude_v"] = s.amplitude_v;
      excitation["bit_s"] = s.bit_s;
      excitation["order"] = s.order;
      break;
    case ctl::ExcitationKind::chirp:
      excitation["amplitude_v"] = s.amplitude_v;
      excitation["f0_hz"] = s.f0_hz;
      excitation["f1_hz"] = s.f1_hz;
      break;
  }
  if (s.closed_loop) excitation["set_point_deg"] = s.set_point_rad / kDeg;
  nlohmann::json hash = nullptr;
  try {
    hash = "fnv1a64:" + config::config_file_hash(config_.file);
  } catch (const std::exception& err) {
    spdlog::warn("identify: the configuration could not be hashed for the sidecar: {}", err.what());
  }
  const std::string& backend = config_.backend;
  const int counts = backend == "aero2" ? config_.aero2.pitch_counts_per_rev
                     : backend == "can" ? config_.can.map.pitch_counts_per_rev
                                        : config_.sim.plant.encoder_counts_per_rev;
  const nlohmann::json j = {{"format", "aero2-identification"},
                            {"version", 1},
                            {"recording", e.recording},
                            {"config_file", std::filesystem::absolute(config_.file).string()},
                            {"config_hash", hash},
                            {"backend", backend},
                            {"base_period_s", config_.loop.base_period_s},
                            {"voltage_limit", config_.loop.voltage_limit},
                            {"encoder_counts_per_rev", counts},
                            {"plan", e.plan},
                            {"excitation", excitation},
                            {"closed_loop", s.closed_loop},
                            {"started_at", e.started_at},
                            {"first_tick", e.first_tick},
                            {"last_tick", e.last_tick},
                            {"ended", e.ended},
                            {"fault", e.fault},
                            {"safety_interventions", e.safety_before}};
  const auto path = e.directory / (e.recording + ".ident.json");
  const auto tmp = e.directory / (e.recording + ".ident.json.tmp");
  {
    std::ofstream out(tmp, std::ios::trunc);
    out << j.dump(2) << "\n";
    if (!out.flush()) throw std::runtime_error("cannot write " + tmp.string());
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot write " + path.string() + ": " + ec.message());
  return path;
}

nlohmann::json PlantService::experiment_status() const {
  nlohmann::json j = {{"active", experiment_.has_value()}};
  if (experiment_ && identify_ != nullptr) {
    const Experiment& e = *experiment_;
    const auto& plan = identify_->plan(e.plan_index);
    const bool playing = e.phase == Experiment::Phase::running;
    const double elapsed =
        static_cast<double>(playing ? identify_->progress().played : e.played) * plan.base_period_s();
    j["plan"] = e.plan;
    j["phase"] = phase_name(static_cast<int>(e.phase));
    j["duration_s"] = plan.duration_s();
    j["elapsed_s"] = elapsed;
    j["remaining_s"] =
        e.phase > Experiment::Phase::running ? 0.0 : std::max(0.0, plan.duration_s() - elapsed);
    j["recording"] = (e.directory / e.recording).string();
  }
  if (!last_experiment_.is_null()) j["last"] = last_experiment_;
  return j;
}

}  // namespace aero2::daemon
