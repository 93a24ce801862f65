#include "aero2/daemon/plant_service.hpp"

#include <poll.h>
#include <sys/eventfd.h>
#include <sys/signalfd.h>
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <set>
#include <thread>
#include <utility>

#include "aero2/base/rt_thread.hpp"
#include "aero2/rt/reference_profile.hpp"

namespace aero2::daemon {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
static_assert(std::atomic<double>::is_always_lock_free, "the RT hand-offs need lock-free atomics");

double round3(double v) {
  return std::round(v * 1e3) / 1e3;
}  // ns resolution is all the clock gives

nlohmann::json timing_json(const rt::TimingSummary& s) {
  return {{"p50", round3(s.p50_us)},   {"p99", round3(s.p99_us)}, {"max", round3(s.max_us)},
          {"mean", round3(s.mean_us)}, {"count", s.count},        {"overflow", s.overflow}};
}

// Fields each command accepts besides "cmd" and "id": anything else is an error (nothing is applied).
const std::vector<std::string>* allowed_fields(const std::string& cmd) {
  static const std::vector<std::string> none;
  static const std::vector<std::string> reference{"deg"};
  static const std::vector<std::string> profile{"name"};
  static const std::vector<std::string> select{"controller", "force"};
  static const std::vector<std::string> record{"file", "format"};
  static const std::vector<std::string> commission{"step"};
  if (cmd == "status" || cmd == "arm" || cmd == "disarm" || cmd == "stop" || cmd == "record_stop" ||
      cmd == "reset")
    return &none;
  if (cmd == "set_reference") return &reference;
  if (cmd == "run_profile") return &profile;
  if (cmd == "select") return &select;
  if (cmd == "record") return &record;
  if (cmd == "commission") return &commission;
  return nullptr;
}

void keep_off_cpu(int cpu) {
  if (const auto refused = base::keep_off_cpu(pthread_self(), cpu))
    std::fprintf(stderr, "aero2d: warning: %s\n", refused->c_str());
}

bool safe_file_name(const std::string& name) {
  if (name.empty() || name.size() > 128 || name.front() == '.') return false;
  for (const char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '.' ||
                    c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

const char* signal_name(std::uint32_t sig) {
  switch (sig) {
    case SIGTERM:
      return "SIGTERM";
    case SIGINT:
      return "SIGINT";
    case SIGHUP:
      return "SIGHUP";
    default:
      return "signal";
  }
}

}  // namespace

PlantService::PlantService(config::SystemConfig config, const ServiceOptions& options)
    : config_(std::move(config)), params_(config_.daemon) {
  if (options.control_socket) params_.control_socket.path = *options.control_socket;
  if (options.telemetry) {
    parse_host_port(*options.telemetry, params_.telemetry.host, params_.telemetry.port);
    params_.telemetry.enabled = true;
  }
  if (options.duration_s) {
    if (!(*options.duration_s > 0.0) || !std::isfinite(*options.duration_s)) {
      throw std::invalid_argument("--duration must be a positive number of seconds");
    }
    const auto ticks =
        static_cast<std::uint64_t>(std::llround(*options.duration_s / config_.loop.base_period_s));
    // Ticks 0 .. N−1 run, the last of them commands 0 V: N samples for N periods.
    stop_tick_ = ticks > 0 ? ticks - 1 : 0;
  }
}

PlantService::~PlantService() {
  if (stop_fd_ >= 0) ::close(stop_fd_);
}

void PlantService::build_controllers() {
  for (const auto& name : config::controller_names()) {
    if (name != config_.controller && !config::controller_configured(config_, name)) {
      skipped_controllers_.push_back(name + ": not configured");  // listed by status, no warning
      continue;
    }
    try {
      auto c = config::make_controller(config_, name);
      c->prepare(ctl::ExecutionMode::real_time);
      controller_names_.push_back(name);
      controller_ptrs_.push_back(c.get());
      controllers_.push_back(std::move(c));
    } catch (const std::exception& e) {
      if (name == config_.controller) throw;  // the selected controller must exist
      skipped_controllers_.push_back(name + ": " + e.what());
      std::fprintf(stderr, "aero2d: warning: controller %s not available: %s\n", name.c_str(), e.what());
    }
  }
  for (std::size_t i = 0; i < controller_names_.size(); ++i) {
    if (controller_names_[i] == config_.controller) selected_ = i;
  }
}

void PlantService::build_profiles() {
  std::vector<rt::ReferenceProfile> profiles;
  profiles.emplace_back("paper_80s", rt::ReferenceProfile::paper_80s().segments());
  std::vector<rt::ReferenceSegment> all_steps;
  for (const double deg : rt::paper_step_targets_deg()) {
    const auto step = rt::ReferenceProfile::step(deg * kDeg);
    all_steps.insert(all_steps.end(), step.segments().begin(), step.segments().end());
  }
  profiles.emplace_back("paper_steps", all_steps);
  for (const double deg : rt::paper_step_targets_deg()) {
    char name[32];
    std::snprintf(name, sizeof name, "step_%g", deg);
    profiles.emplace_back(name, rt::ReferenceProfile::step(deg * kDeg).segments());
  }
  reference_ = std::make_unique<rt::ReferencePlayer>(std::move(profiles), config_.loop.base_period_s,
                                                     params_.start.reference_deg * kDeg);
}

void PlantService::on_tick(const rt::TickRecord& in) noexcept {
  // A loop thread started again (first arm, reset, after commissioning) counts from 0: the consumers see one
  // continuous run (seq and tick go on), and the stop tick of a restart is not the end of the run.
  rt::TickRecord record = in;
  record.seq += seq_offset_;
  record.sample.tick += tick_offset_;
  record.sample.time_s += static_cast<double>(tick_offset_) * config_.loop.base_period_s;
  if (record.final && runner_restarting_.load(std::memory_order_acquire) &&
      record.sample.state != rt::LoopState::faulted)
    record.final = false;
  if (telemetry_) telemetry_->offer(record, backend_->amplifiers_enabled());
  if (recorder_) recorder_->offer(record);
}

std::string PlantService::status_line() const {
  const rt::TickRecord rec = runner_->latest();
  const auto wake = runner_->stats().wakeup.summary();
  char text[256];
  std::snprintf(text, sizeof text,
                "%s %s pitch %.2f deg ref %.2f deg u %.2f V | p99 %.0f us max %.0f us overruns %llu%s",
                rt::to_string(rec.sample.state), controller_names_[rec.sample.controller_slot].c_str(),
                rec.sample.pitch_rad / kDeg, rec.sample.reference_rad / kDeg, rec.sample.voltage, wake.p99_us,
                wake.max_us, static_cast<unsigned long long>(runner_->stats().overruns.load()),
                runner_->setup().degraded() ? " | RT DEGRADED" : "");
  return text;
}

nlohmann::json PlantService::status_json() const {
  const rt::TickRecord rec = runner_->latest();
  const rt::Sample& s = rec.sample;
  const auto& stats = runner_->stats();
  nlohmann::json j;
  j["ok"] = true;
  j["pitch_deg"] = s.pitch_rad / kDeg;
  j["reference_deg"] = s.reference_rad / kDeg;
  j["voltage"] = s.voltage;
  j["controller_voltage"] = s.controller_voltage;
  if (std::isfinite(s.truth_pitch_rad)) j["truth_pitch_deg"] = s.truth_pitch_rad / kDeg;
  j["controller"] = controller_names_[s.controller_slot];
  j["controllers"] = controller_names_;
  // Updates that applied a fallback law (MPC: solver late, failed or over budget), per controller. The
  // controllers count them in atomics of their own: readable from this thread.
  nlohmann::json fallbacks = nlohmann::json::object();
  for (std::size_t i = 0; i < controller_names_.size(); ++i)
    fallbacks[controller_names_[i]] = controller_ptrs_[i]->fallback_count();
  j["fallbacks"] = fallbacks;
  j["state"] = rt::to_string(s.state);
  j["backend"] = std::string(backend_->name());
  j["amplifiers"] = backend_->amplifiers_enabled();
  j["time_s"] = s.time_s;
  j["tick"] = s.tick;
  j["uptime_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  j["stopping"] = stop_requested_.load();
  if (latched_) {
    j["fault"] = latched_fault_;
  } else if (runner_->finished() && s.state == rt::LoopState::faulted) {
    j["fault"] = {{"code", hal::to_string(loop_->fault().code)}, {"message", loop_->fault().message()}};
  } else if (s.fault != hal::FaultCode::none) {
    j["fault"] = {{"code", hal::to_string(s.fault)}};
  } else {
    j["fault"] = nullptr;
  }
  // Physical backends latch a fault: the loop stays in the safe state until `reset` then `arm`.
  j["physical"] = physical_;
  j["latched"] = latched_;
  j["previous_run"] = previous_run_;
  if (commissioning_) {
    nlohmann::json checks = nlohmann::json::array();
    for (const auto& c : commissioning_->results()) checks.push_back(to_json(c));
    j["commissioning"] = {{"active", true},
                          {"checks", checks},
                          {"max_abs_voltage", commissioning_->max_abs_voltage()},
                          {"max_abs_pitch_deg", commissioning_->max_abs_pitch_deg()}};
  } else {
    j["commissioning"] = {{"active", false}, {"report", commissioning_report_}};
  }
  if (run_state_ && !run_state_->problem().empty()) j["state_store_problem"] = run_state_->problem();
  const auto ref = reference_->status();
  if (ref.profile >= 0) {
    const auto& p = reference_->profiles()[static_cast<std::size_t>(ref.profile)];
    j["profile"] = {{"name", p.name()},
                    {"elapsed_s", ref.profile_elapsed_s},
                    {"duration_s", p.duration_s()},
                    {"finished", ref.profile_finished}};
  } else {
    j["profile"] = nullptr;
  }
  nlohmann::json loop;
  loop["period_us"] = config_.loop.base_period_s * 1e6;
  loop["ticks"] = stats.ticks.load();
  loop["wakeup_latency_us"] = timing_json(stats.wakeup.summary());
  loop["overruns"] = stats.overruns.load();
  loop["skipped_periods"] = stats.skipped_periods.load();
  loop["compute_us"] = {{"read", timing_json(stats.read.summary())},
                        {"controller", timing_json(stats.control.summary())},
                        {"write", timing_json(stats.write.summary())},
                        {"tick", timing_json(stats.tick.summary())}};
  j["loop"] = loop;
  const auto& setup = runner_->setup();
  j["rt"] = {{"degraded", setup.degraded()},
             {"problems", setup.problems},
             {"sched_fifo", setup.sched_fifo},
             {"priority", setup.priority},
             {"memory_locked", setup.memory_locked},
             {"cpu", setup.affinity ? nlohmann::json(setup.cpu) : nlohmann::json(nullptr)},
             {"dma_latency_held", setup.dma_latency_held},
             {"require", params_.rt.require}};
  if (telemetry_) {
    const auto c = telemetry_->counters();
    j["telemetry"] = {{"enabled", true},
                      {"destination", telemetry_->destination()},
                      {"source", telemetry_->source_address()},
                      {"decimation", telemetry_->decimation()},
                      {"offered", c.offered},
                      {"sent", c.sent},
                      {"queue_drops", c.queue_drops},
                      {"send_drops", c.send_drops},
                      {"send_errors", c.send_errors}};
  } else {
    j["telemetry"] = {{"enabled", false}};
  }
  const auto r = recorder_->status();
  j["record"] = {{"active", r.active},   {"path", r.path}, {"format", r.format},
                 {"written", r.written}, {"lost", r.lost}, {"queue_drops", r.queue_drops},
                 {"error", r.error}};
  j["control_socket"] = {{"path", params_.control_socket.path.string()},
                         {"clients", server_ ? server_->client_count() : 0}};
  if (!skipped_controllers_.empty()) j["unavailable_controllers"] = skipped_controllers_;
  std::vector<std::string> profiles;
  for (const auto& p : reference_->profiles()) profiles.push_back(p.name());
  j["profiles"] = profiles;
  return j;
}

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
  pending_check_ = [this, check = std::move(applied)] {
    const std::unique_lock lock(lifecycle_mutex_, std::try_to_lock);
    return lock.owns_lock() && check();
  };
}

nlohmann::json PlantService::handle_checked(const nlohmann::json& request) {
  const auto cmd_it = request.find("cmd");
  if (cmd_it == request.end() || !cmd_it->is_string()) return error_reply("missing \"cmd\" (a string)");
  const std::string cmd = cmd_it->get<std::string>();
  const auto* fields = allowed_fields(cmd);
  if (fields == nullptr) return error_reply("unknown command '" + cmd + "'");
  for (const auto& [key, value] : request.items()) {
    if (key == "cmd" || key == "id") continue;
    if (std::find(fields->begin(), fields->end(), key) == fields->end()) {
      return error_reply("unknown field '" + key + "' for " + cmd);
    }
  }

  if (cmd == "status") return status_json();
  if (stop_requested_.load() && cmd != "record_stop") return error_reply("stopping: command refused");

  if (cmd == "set_reference") {
    const auto deg = request.find("deg");
    if (deg == request.end() || !deg->is_number())
      return error_reply("set_reference needs \"deg\" (a number)");
    const double value = deg->get<double>();
    const double limit = params_.control_socket.max_reference_deg;
    if (!std::isfinite(value) || std::abs(value) > limit) {
      return error_reply("reference must be within ±" + std::to_string(limit) + " deg");
    }
    if (!reference_->request_constant(value * kDeg)) return error_reply("busy: too many pending requests");
    reply_when_applied([this, value] { return runner_->latest().sample.reference_rad == value * kDeg; });
    return {{"ok", true}, {"reference_deg", value}, {"applied", false}};
  }
  if (cmd == "run_profile") {
    const auto name = request.find("name");
    if (name == request.end() || !name->is_string())
      return error_reply("run_profile needs \"name\" (a string)");
    const auto index = reference_->find(name->get<std::string>());
    if (!index) {
      std::string list;
      for (const auto& p : reference_->profiles()) list += (list.empty() ? "" : ", ") + p.name();
      return error_reply("unknown profile '" + name->get<std::string>() + "' (profiles: " + list + ")");
    }
    if (!reference_->request_profile(*index)) return error_reply("busy: too many pending requests");
    const int wanted = static_cast<int>(*index);
    reply_when_applied([this, wanted] { return reference_->status().profile == wanted; });
    return {{"ok", true},
            {"profile", reference_->profiles()[*index].name()},
            {"duration_s", reference_->profiles()[*index].duration_s()},
            {"applied", false}};
  }
  if (cmd == "select") {
    const auto name = request.find("controller");
    if (name == request.end() || !name->is_string())
      return error_reply("select needs \"controller\" (a string)");
    const auto it = std::find(controller_names_.begin(), controller_names_.end(), name->get<std::string>());
    if (it == controller_names_.end()) {
      std::string list;
      for (const auto& n : controller_names_) list += (list.empty() ? "" : ", ") + n;
      return error_reply("unknown controller '" + name->get<std::string>() + "' (available: " + list + ")");
    }
    const auto slot = static_cast<std::size_t>(it - controller_names_.begin());
    const auto force = request.find("force");
    if (force != request.end() && !force->is_boolean()) return error_reply("\"force\" must be true or false");
    const bool forced = force != request.end() && force->get<bool>();
    // A switch that is not bumpless moves the voltage at once (a mechanical shock on a real motor): on a
    // physical backend it happens only when the request says so. The slew limit applies either way.
    if (backend_->physical() && !controller_ptrs_[slot]->bumpless() && !forced &&
        runner_->latest().sample.controller_slot != slot) {
      return error_reply("select " + *it +
                         ": the switch is not bumpless (the voltage would jump); refused on a physical "
                         "backend unless the request has \"force\": true");
    }
    loop_->request_select(slot);
    // The switch happens at the next tick; the reply says whether it took effect.
    reply_when_applied([this, slot] { return runner_->latest().sample.controller_slot == slot; });
    return {{"ok", true},
            {"controller", *it},
            {"bumpless", controller_ptrs_[slot]->bumpless()},
            {"applied", false}};
  }
  if (cmd == "commission") {
    const auto step = request.find("step");
    if (step == request.end() || !step->is_string())
      return error_reply("commission needs \"step\": begin, a step name, finish or abort");
    return commission(step->get<std::string>());
  }
  if (commissioning_ && cmd != "record" && cmd != "record_stop") {
    return error_reply("commissioning in progress: `" + cmd + "` refused until it finishes or is aborted");
  }
  if (cmd == "reset") return reset_fault();
  if (cmd == "arm" || cmd == "disarm") {
    if (latched_) {
      return error_reply(
          "faulted (" + latched_fault_.value("code", std::string("?")) + ": " +
          latched_fault_.value("message", std::string()) +
          "): the fault is latched; check the bench, then `aero2ctl reset`, then `aero2ctl arm`");
    }
    if (runner_->latest().sample.state == rt::LoopState::faulted)
      return error_reply("faulted: the loop cannot be armed");
    // A physical backend starts with the amplifiers off: the first `arm` enables them (activate()).
    if (cmd == "arm" && physical_ && !backend_->amplifiers_enabled()) return arm_physical();
    loop_->request_arm(cmd == "arm");
    return {{"ok", true}, {"state_requested", cmd == "arm" ? "armed" : "disarmed"}};
  }
  if (cmd == "stop") {
    stop_requested_.store(true);
    // The loop's stop tick (0 V) is the next one: asked here directly, not via the main thread's wake-up.
    runner_->request_stop();
    const std::uint64_t one = 1;
    (void)!::write(stop_fd_, &one, sizeof one);
    // The last tick the loop had published when the stop was taken: its stop tick follows it.
    return {{"ok", true}, {"stopping", true}, {"tick", runner_->latest().sample.tick}};
  }
  if (cmd == "record") {
    const auto file = request.find("file");
    if (file == request.end() || !file->is_string() || !safe_file_name(file->get<std::string>())) {
      return error_reply("record needs \"file\": a plain file name (letters, digits, . _ -) in " +
                         recorder_->params().directory.string());
    }
    RecordFormat format = RecordFormat::csv;
    const auto f = request.find("format");
    if (f != request.end()) {
      if (!f->is_string() || (*f != "csv" && *f != "binary"))
        return error_reply("format must be \"csv\" or \"binary\"");
      format = *f == "csv" ? RecordFormat::csv : RecordFormat::binary;
    }
    std::error_code ec;
    std::filesystem::create_directories(recorder_->params().directory, ec);
    const auto path = recorder_->params().directory / file->get<std::string>();
    try {
      recorder_->begin(path, format);
    } catch (const std::exception& e) {
      return error_reply(e.what());
    }
    return {{"ok", true}, {"path", path.string()}};
  }
  if (cmd == "record_stop") {
    recorder_->end();
    const auto r = recorder_->status();
    return {{"ok", true}, {"path", r.path}, {"written", r.written}, {"lost", r.lost}};
  }
  return error_reply("unknown command '" + cmd + "'");
}

int PlantService::run(int signal_fd) {
  started_ = std::chrono::steady_clock::now();
  stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (stop_fd_ < 0) throw std::runtime_error(std::string("eventfd: ") + std::strerror(errno));

  // With the loop pinned (rt.cpu), every other thread of the process (this one and all it creates: the
  // workers, the controllers' solver threads) stays off that CPU. The kernel may run without preemption
  // (PREEMPT_NONE): another thread's system call on the loop's CPU would delay its wake-up.
  keep_off_cpu(params_.rt.cpu);

  // configure: everything that can fail does so here, before anything is powered.
  build_controllers();
  build_profiles();
  std::optional<std::size_t> start_profile;
  if (!params_.start.profile.empty()) start_profile = reference_->find(params_.start.profile);

  // The single-instance check (binding the control socket) comes before anything touches an output: a
  // second daemon with the same configuration must leave the first one's recording, telemetry and device
  // alone. The server answers nobody until server_->start() below.
  server_ = std::make_unique<ControlSocketServer>(params_.control_socket, *this);

  backend_ = std::make_unique<ObservedBackend>(config::make_backend(config_));
  physical_ = backend_->physical();
  run_state_ = std::make_unique<RunStateStore>(params_.state_directory);
  previous_run_ = run_state_->begin_run(std::string(backend_->name()), config_.file.string());
  bool arm_at_start = params_.start.arm;
  if (RunStateStore::ended_uncleanly(previous_run_)) {
    // The previous aero2d died without its stop path (crash, SIGKILL, systemd's watchdog): whatever it was
    // doing, this start does not drive the plant until a person arms it.
    std::fprintf(stderr,
                 "aero2d: warning: the previous run (pid %ld, started %s) ended without a clean stop%s%s; "
                 "starting disarmed\n",
                 previous_run_.value("pid", 0L), previous_run_.value("started_at", std::string("?")).c_str(),
                 previous_run_["fault"].is_object() ? "; its last fault: " : "",
                 previous_run_["fault"].is_object()
                     ? previous_run_["fault"].value("message", std::string()).c_str()
                     : "");
    arm_at_start = false;
  }
  if (physical_ && arm_at_start) {
    std::fprintf(stderr,
                 "aero2d: warning: daemon.arm_at_start is true on the physical backend %s: the controller "
                 "drives the motors from the first tick\n",
                 std::string(backend_->name()).c_str());
  }
  guard_ = std::make_unique<BackendGuard>(*backend_);
  try {
    backend_->configure();
  } catch (const hal::Error& e) {
    // No SDK, no device, no interface: nothing was powered. One line, and a code systemd does not retry.
    std::fprintf(stderr, "aero2d: backend unavailable: %s\n", e.what());
    run_state_->end_run(std::string("backend unavailable: ") + e.what(), kExitUnavailable);
    return kExitUnavailable;
  }
  if (physical_) {
    // The bench is there: has this configuration been commissioned? Reports are keyed by the file's hash, so
    // an edited file needs a new one.
    try {
      const std::string hash = config_file_hash(config_.file);
      const bool matches = commissioning_report_matches(params_.state_directory, hash);
      commissioning_report_ = {{"path", commissioning_report_path(params_.state_directory, hash).string()},
                               {"matches", matches}};
      if (!matches) {
        std::fprintf(stderr,
                     "aero2d: warning: no passed commissioning report matches this configuration (hash %s, "
                     "looked for %s): run `aero2ctl commission` before the first closed-loop run "
                     "(docs/bench.md)\n",
                     hash.c_str(), commissioning_report_["path"].get<std::string>().c_str());
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "aero2d: warning: cannot check the commissioning report: %s\n", e.what());
    }
  }
  loop_ = std::make_unique<rt::ControlLoop>(config_.loop, *backend_, controller_ptrs_, selected_);
  if (params_.telemetry.enabled)
    telemetry_ = std::make_unique<TelemetrySender>(params_.telemetry, controller_names_);
  recorder_ = std::make_unique<SampleRecorder>(params_.record, controller_names_, config_.loop.base_period_s);
  rt::TickSink* sinks[] = {this};
  runner_ = std::make_unique<rt::RealtimeRunner>(*loop_, *reference_, params_.rt, sinks, stop_tick_);
  if (auto* clock = dynamic_cast<hal::SampleClock*>(&backend_->inner())) runner_->use_sample_clock(*clock);

  // activate: on a physical backend only when armed (amplifiers stay off until a person arms the loop).
  if (!physical_ || arm_at_start) backend_->activate();
  if (telemetry_) telemetry_->start();
  recorder_->start();
  if (arm_at_start) loop_->request_arm(true);
  if (start_profile) reference_->request_profile(*start_profile);
  try {
    const auto& setup = runner_->start();
    for (const auto& p : setup.problems)
      std::fprintf(stderr, "aero2d: warning: real-time degraded: %s\n", p.c_str());
  } catch (const rt::RealtimeSetupError& e) {
    std::fprintf(stderr, "aero2d: fault: %s\n", e.what());
    return shutdown("real-time set-up refused", kExitFault);
  }
  // READY means the loop runs: wait for its first tick (a few ms; 1 s at most).
  for (int i = 0; i < 1000 && runner_->heartbeat() == 0 && !runner_->finished(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  server_->start();
  std::fprintf(
      stderr,
      "aero2d: running: backend %s, controller %s, period %.3f ms, control socket %s, telemetry %s%s\n",
      std::string(backend_->name()).c_str(), controller_names_[selected_].c_str(),
      config_.loop.base_period_s * 1e3, params_.control_socket.path.c_str(),
      telemetry_ ? telemetry_->destination().c_str() : "off",
      runner_->setup().degraded() ? " (real-time DEGRADED)" : "");
  notifier_.ready(status_line());

  // run: the main thread waits for a stop cause and feeds the systemd watchdog while the loop lives.
  const auto watchdog = notifier_.watchdog_interval();
  auto poll_ms = std::chrono::milliseconds(100);
  if (watchdog.count() > 0) {
    poll_ms = std::min(poll_ms, std::chrono::duration_cast<std::chrono::milliseconds>(watchdog / 8));
    if (poll_ms.count() < 1) poll_ms = std::chrono::milliseconds(1);
  }
  std::string cause;
  std::uint64_t last_beat = 0;
  auto last_ping = std::chrono::steady_clock::now();
  auto last_status = last_ping;
  auto stop_sent_at = std::chrono::steady_clock::time_point{};
  bool stall_reported = false;
  for (;;) {
    int finished_fd = -1;  // poll() ignores -1: a latched fault has no loop thread to wait for
    {
      const std::lock_guard lock(lifecycle_mutex_);
      if (!latched_) finished_fd = runner_->finished_fd();
    }
    pollfd fds[3] = {{signal_fd, POLLIN, 0}, {finished_fd, POLLIN, 0}, {stop_fd_, POLLIN, 0}};
    ::poll(fds, 3, static_cast<int>(poll_ms.count()));
    bool signalled = false;
    if ((fds[0].revents & POLLIN) != 0) {
      signalfd_siginfo info{};
      if (::read(signal_fd, &info, sizeof info) == static_cast<ssize_t>(sizeof info) && cause.empty()) {
        cause = signal_name(info.ssi_signo);
        WorkerThread::boost_thread(pthread_self());
        stop_requested_.store(true);  // also ends a waiting commissioning step within a period
        signalled = true;
      }
    }
    // The control thread may replace runner_ (reset, first arm on a physical backend) or run a long
    // commissioning step: hold the lock while this iteration looks at runner_. Without a stop to deliver,
    // do not wait for a busy control thread: keep systemd's watchdog fed while it commissions.
    std::unique_lock lock(lifecycle_mutex_, std::defer_lock);
    if (signalled || !lock.try_lock()) {
      if (!signalled) {
        const auto t = std::chrono::steady_clock::now();
        if (commissioning_active_.load() && watchdog.count() > 0 && t - last_ping >= watchdog / 4) {
          notifier_.watchdog();
          last_ping = t;
        }
        continue;
      }
      lock.lock();
    }
    const auto now = std::chrono::steady_clock::now();
    if (signalled) {
      runner_->request_stop();
      stop_sent_at = now;
    }
    if ((fds[2].revents & POLLIN) != 0 && cause.empty()) {
      std::uint64_t v = 0;
      (void)!::read(stop_fd_, &v, sizeof v);
      cause = "stop command";
      runner_->request_stop();
      stop_sent_at = now;
    }
    if (runner_->finished()) {
      // A physical backend latches its fault and keeps serving; a stop request ends a latched daemon too.
      // While commissioning, the loop thread was stopped on purpose.
      if (!cause.empty()) break;
      if (!commissioning_ && (!physical_ || runner_->exit_reason() != rt::RunnerExit::faulted)) break;
      if (!commissioning_ && !latched_) {
        (void)runner_->join();
        latch_fault(hal::to_string(loop_->fault().code), loop_->fault().message());
      }
    }
    if (!cause.empty() && now - stop_sent_at > std::chrono::seconds(1)) {
      // The loop thread did not take its stop tick: it is stuck. Force the safe state from here and leave
      // without waiting for it (joining would hang); the race with a stuck thread is the lesser risk.
      std::fprintf(
          stderr, "aero2d: fault: the loop thread did not stop within 1 s; forcing 0 V and amplifiers off\n");
      (void)backend_->write(hal::Command{0.0});
      backend_->deactivate();
      std::fflush(stderr);
      std::_Exit(kExitFault);
    }
    const std::uint64_t beat = runner_->heartbeat();
    if (latched_ || commissioning_) {
      // Latched on purpose, or commissioning (its own thread drives the backend): the daemon is healthy and
      // must not be restarted by the systemd watchdog.
      if (watchdog.count() > 0 && now - last_ping >= watchdog / 4) {
        notifier_.watchdog();
        last_ping = now;
      }
      last_beat = beat;
    } else if (beat != last_beat) {
      stall_reported = false;
      if (watchdog.count() > 0 && now - last_ping >= watchdog / 4) {
        notifier_.watchdog();  // only while the loop's heartbeat advances
        last_ping = now;
      }
      last_beat = beat;
    } else if (!stall_reported && now - last_ping > std::chrono::milliseconds(500)) {
      std::fprintf(stderr,
                   "aero2d: error: the loop heartbeat stopped advancing; the systemd watchdog is not fed\n");
      stall_reported = true;
    }
    if (now - last_status >= std::chrono::seconds(1)) {
      notifier_.status(status_line());
      last_status = now;
    }
  }
  rt::RunnerExit exit = rt::RunnerExit::running;
  bool latched = false;
  {
    // From here on the control thread refuses everything but status and record_stop, so runner_ stays
    // this one; shutdown() runs without the lock (it joins the control thread).
    const std::lock_guard lock(lifecycle_mutex_);
    stop_requested_.store(true);
    if (commissioning_) {
      commissioning_.reset();  // its thread ends at 0 V; shutdown() then deactivates the backend
      commissioning_active_.store(false);
    }
    exit = runner_->join();
    latched = latched_;
  }
  if (cause.empty()) cause = exit == rt::RunnerExit::duration ? "duration reached" : rt::to_string(exit);
  if (latched) {
    return shutdown(cause + " (fault latched: " + latched_fault_.value("message", std::string()) + ")",
                    kExitOk);
  }
  if (exit == rt::RunnerExit::faulted) {
    run_state_->record_fault(hal::to_string(loop_->fault().code), loop_->fault().message());
    std::fprintf(stderr, "aero2d: fault: %s: %s\n", hal::to_string(loop_->fault().code),
                 loop_->fault().message());
    return shutdown("fault: " + std::string(loop_->fault().message()), kExitFault);
  }
  return shutdown(cause, kExitOk);
}

int PlantService::shutdown(const std::string& cause, int code) {
  // Leaving quickly matters more than fairness now: the rest of the exit path runs above normal load.
  WorkerThread::boost_thread(pthread_self());
  stop_requested_.store(true);
  notifier_.stopping(cause);
  runner_->request_stop();
  runner_
      ->join();  // the loop thread is gone: this thread may now use the backend and the queues' producer end
  loop_last_command_ = backend_->last_command();
  const rt::TickRecord last = runner_->latest();
  guard_->release();  // 0 V, amplifiers off, device released
  if (telemetry_) {
    // The closing datagram: the loop's last record, with the amplifiers now off.
    rt::TickRecord closing = last;
    closing.final = true;
    telemetry_->offer(closing, backend_->amplifiers_enabled());
  }
  server_->stop();
  if (telemetry_) telemetry_->stop();
  recorder_->stop();

  const auto rec = recorder_->status();
  int result = code;
  if (recorder_->failed()) {
    std::fprintf(stderr, "aero2d: error: recording %s: %llu samples lost%s%s\n", rec.path.c_str(),
                 static_cast<unsigned long long>(rec.lost), rec.error.empty() ? "" : "; ", rec.error.c_str());
    if (result == kExitOk) result = kExitRecordLoss;
  }
  nlohmann::json final_status = status_json();
  final_status["exit"] = {{"cause", cause},
                          {"code", result},
                          {"last_loop_command_v", loop_last_command_},
                          {"amplifiers", backend_->amplifiers_enabled()}};
  std::printf("%s\n", final_status.dump().c_str());
  std::fflush(stdout);
  const auto wake = runner_->stats().wakeup.summary();
  std::fprintf(
      stderr,
      "aero2d: stopped (%s): last loop command %.3f V, amplifiers %s; %llu ticks, wake-up latency p50 %.0f "
      "p99 %.0f max %.0f us, %llu overruns\n",
      cause.c_str(), loop_last_command_, backend_->amplifiers_enabled() ? "ON" : "off",
      static_cast<unsigned long long>(runner_->stats().ticks.load()), wake.p50_us, wake.p99_us, wake.max_us,
      static_cast<unsigned long long>(runner_->stats().overruns.load()));
  run_state_->end_run(cause, result);
  return result;
}

void PlantService::latch_fault(const std::string& code, const std::string& message) {
  // The loop's fault tick already wrote 0 V and deactivated the backend (amplifiers off, LED fault colour);
  // repeat it from here, now that the loop thread has ended, in case a write in that tick failed.
  (void)backend_->write(hal::Command{0.0});
  backend_->deactivate();
  latched_ = true;
  latched_fault_ = {{"code", code}, {"message", message}, {"at", utc_now_iso8601()}};
  run_state_->record_fault(code, message);
  std::fprintf(
      stderr,
      "aero2d: fault: %s: %s\naero2d: fault latched: 0 V, amplifiers off; the daemon stays up. Check "
      "the bench, then `aero2ctl reset` and `aero2ctl arm`\n",
      code.c_str(), message.c_str());
  notifier_.status("FAULT LATCHED: " + code + ": " + message);
}

std::string PlantService::restart_runner(bool new_loop, bool arm) {
  runner_restarting_.store(true, std::memory_order_release);
  if (!runner_->finished()) runner_->request_stop();  // the stop tick commands 0 V
  (void)runner_->join();
  runner_restarting_.store(false, std::memory_order_release);
  const rt::TickRecord last = runner_->latest();
  // No loop thread runs now: the next one's records continue these (on_tick).
  seq_offset_ += runner_->stats().ticks.load();
  tick_offset_ += last.sample.tick + 1;
  runner_.reset();
  if (new_loop)
    loop_ = std::make_unique<rt::ControlLoop>(config_.loop, *backend_, controller_ptrs_, selected_);
  // The new runner counts ticks from 0: restart any profile from a constant reference at the last value.
  (void)reference_->request_constant(last.sample.reference_rad);
  rt::TickSink* sinks[] = {this};
  runner_ = std::make_unique<rt::RealtimeRunner>(*loop_, *reference_, params_.rt, sinks);
  if (auto* clock = dynamic_cast<hal::SampleClock*>(&backend_->inner())) runner_->use_sample_clock(*clock);
  if (arm) loop_->request_arm(true);
  try {
    (void)runner_->start();
  } catch (const std::exception& e) {
    return std::string("the loop could not start again: ") + e.what();
  }
  for (int i = 0; i < 1000 && runner_->heartbeat() == 0 && !runner_->finished(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  return "";
}

nlohmann::json PlantService::arm_physical() {
  // The loop thread stops (0 V), the amplifiers are enabled from this thread, and a new loop thread arms
  // at its first tick. On the Aero 2 the hardware watchdog keeps running: the gap is a few ms.
  runner_restarting_.store(true, std::memory_order_release);
  if (!runner_->finished()) runner_->request_stop();
  (void)runner_->join();
  runner_restarting_.store(false, std::memory_order_release);
  try {
    backend_->activate();
  } catch (const std::exception& e) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
    return error_reply(std::string("arm: the amplifiers could not be enabled: ") + e.what() +
                       " (fault latched)");
  }
  const std::string problem = restart_runner(false, true);
  if (!problem.empty()) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), problem);
    return error_reply("arm: " + problem + " (fault latched)");
  }
  return {{"ok", true}, {"state_requested", "armed"}, {"amplifiers", backend_->amplifiers_enabled()}};
}

nlohmann::json PlantService::reset_fault() {
  if (!latched_)
    return error_reply("reset: no latched fault (state " +
                       std::string(rt::to_string(runner_->latest().sample.state)) + ")");
  // configure() again: the board is reopened, 0 V, amplifiers off, the encoder zeroed (the beam must rest),
  // LED "armed", watchdog started. The loop restarts disarmed; `arm` then enables the amplifiers.
  try {
    backend_->configure();
  } catch (const std::exception& e) {
    latched_fault_["reset_error"] = e.what();
    return error_reply(std::string("reset: the backend could not be configured: ") + e.what() +
                       " (still faulted)");
  }
  const std::string problem = restart_runner(true, false);
  if (!problem.empty()) {
    latched_fault_["reset_error"] = problem;
    return error_reply("reset: " + problem + " (still faulted)");
  }
  const nlohmann::json cleared = latched_fault_;
  latched_ = false;
  latched_fault_ = nullptr;
  run_state_->record_reset();
  std::fprintf(stderr, "aero2d: fault reset (%s): disarmed, amplifiers off; `arm` runs the controller\n",
               cleared.value("code", std::string("?")).c_str());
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
    runner_restarting_.store(true, std::memory_order_release);
    if (!runner_->finished()) runner_->request_stop();
    (void)runner_->join();
    runner_restarting_.store(false, std::memory_order_release);
    backend_->deactivate();
    try {
      backend_->configure();
    } catch (const std::exception& e) {
      latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
      return error_reply(std::string("commission: the backend could not be configured: ") + e.what() +
                         " (fault latched)");
    }
    const bool opposed = config_.aero2.motor_mode == hal::MotorMode::opposed;
    commissioning_ = std::make_unique<CommissioningSession>(
        *backend_, *access, params_.commissioning, config_.loop.base_period_s, opposed, stop_requested_);
    commissioning_active_.store(true);
    std::fprintf(stderr, "aero2d: commissioning: loop stopped, own limits ±%.1f V, pitch ±%.1f deg\n",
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
          commissioning_report_matches(params_.state_directory, config_file_hash(config_.file));
      reply["report"] = path.string();
      reply["passed"] = passed;
      commissioning_report_ = {{"path", path.string()}, {"matches", passed}};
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
  backend_->deactivate();  // amplifiers off
  try {
    backend_->configure();  // a fresh start: the watchdog test may have left the watchdog expired
  } catch (const std::exception& e) {
    latch_fault(hal::to_string(hal::FaultCode::device_error), e.what());
    return e.what();
  }
  const std::string problem = restart_runner(true, false);
  if (!problem.empty()) latch_fault(hal::to_string(hal::FaultCode::device_error), problem);
  std::fprintf(stderr, "aero2d: commissioning ended: loop restarted disarmed\n");
  return problem;
}

}  // namespace aero2::daemon
