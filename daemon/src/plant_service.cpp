#include "aero2/daemon/plant_service.hpp"

#include <poll.h>
#include <spdlog/spdlog.h>
#include <sys/eventfd.h>
#include <sys/signalfd.h>
#include <time.h>
#include <unistd.h>

#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <thread>
#include <utility>

#include "aero2/base/rt_thread.hpp"
#include "aero2/daemon/loop_supervisor.hpp"
#include "aero2/rt/paper_profiles.hpp"
#include "aero2/system/profile_file.hpp"

namespace aero2::daemon {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
static_assert(std::atomic<double>::is_always_lock_free, "the RT hand-offs need lock-free atomics");

void keep_off_cpu(int cpu) {
  if (const auto refused = base::keep_off_cpu(pthread_self(), cpu)) spdlog::warn("{}", *refused);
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
  // Every configured controller is selectable; the selected one must build, the others are listed with
  // the reason when they do not (status: unavailable_controllers).
  controllers_ = config::build_controller_set(config_, {"all", config_.controller, true, true},
                                              ctl::ExecutionMode::real_time);
  for (const auto& left : controllers_.left_out) {
    if (left.failed) spdlog::warn("controller {} not available: {}", left.name, left.reason);
  }
  selected_ = controllers_.slot_of(config_.controller).value_or(0);
  // The identification experiment's controller, for the `identify` command (plant_identify.cpp).
  if (const auto slot = controllers_.slot_of("identify")) {
    identify_ = dynamic_cast<ctl::IdentificationController*>(controllers_.slots[*slot]);
    identify_slot_ = *slot;
  }
}

void PlantService::build_profiles() {
  // The built-in profiles and daemon.profile_dir's files, loaded and checked here, before the loop runs.
  reference_ = std::make_unique<rt::ReferencePlayer>(
      config::daemon_profiles(config_), config_.loop.base_period_s, params_.start.reference_deg * kDeg);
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

StatusSnapshot PlantService::snapshot() const {
  StatusSnapshot s;
  s.latest = runner_->latest();
  s.controllers = controllers_.names;
  if (identify_ != nullptr) s.experiments = {controllers_.names[identify_slot_]};
  // The controllers count their fallbacks in atomics of their own: readable from this thread.
  for (const auto* c : controllers_.slots) {
    s.fallbacks.push_back(c->fallback_count());
    s.conditions.emplace_back(c->condition());
  }
  for (std::size_t i = 0; i < controllers_.slots.size(); ++i)
    s.safety_interventions.push_back(loop_ ? loop_->safety_interventions(i) : 0);
  for (const auto& left : controllers_.left_out)
    s.unavailable_controllers.push_back(left.name + ": " + left.reason);
  s.backend = std::string(backend_->name());
  s.amplifiers = backend_->amplifiers_enabled();
  s.physical = physical_;
  s.uptime_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  s.stopping = stop_requested_.load();
  s.latched = latched_;
  s.latched_fault = latched_fault_;
  s.loop_finished = runner_->finished();
  if (s.loop_finished) {
    s.loop_fault_code = hal::to_string(loop_->fault().code);
    s.loop_fault_message = loop_->fault().message();
  }
  s.previous_run = previous_run_;
  s.disarmed_cause = disarmed_cause_;
  if (commissioning_) {
    s.commissioning = StatusSnapshot::Commissioning{
        commissioning_->results(), commissioning_->max_abs_voltage(), commissioning_->max_abs_pitch_deg()};
  }
  s.commissioning_report = commissioning_report_;
  if (run_state_) s.state_store_problem = run_state_->problem();
  s.identify = experiment_status();
  const auto ref = reference_->status();
  if (ref.profile >= 0) {
    const auto& p = reference_->profiles()[static_cast<std::size_t>(ref.profile)];
    s.profile =
        StatusSnapshot::Profile{p.name(), ref.profile_elapsed_s, p.duration_s(), ref.profile_finished};
  }
  for (const auto& p : reference_->profiles()) s.profiles.push_back(p.name());
  const auto& stats = runner_->stats();
  s.period_s = config_.loop.base_period_s;
  s.ticks = stats.ticks.load();
  s.overruns = stats.overruns.load();
  s.skipped_periods = stats.skipped_periods.load();
  s.wakeup = stats.wakeup.summary();
  s.read = stats.read.summary();
  s.control = stats.control.summary();
  s.write = stats.write.summary();
  s.tick = stats.tick.summary();
  s.setup = runner_->setup();
  s.rt_required = params_.rt.require;
  if (telemetry_) {
    s.telemetry = StatusSnapshot::Telemetry{telemetry_->destination(), telemetry_->source_address(),
                                            telemetry_->decimation(), telemetry_->counters()};
  }
  s.record = recorder_->status();
  s.control_socket = params_.control_socket.path.string();
  s.clients = server_ ? server_->client_count() : 0;
  return s;
}

MetricsSample PlantService::metrics_sample() const {
  // The same snapshot as `status`, under the same lock (runner_ may be replaced by a reset or the first arm).
  // Reads the loop's atomics and histograms only: the RT thread does no extra work for a scrape.
  const std::lock_guard lock(lifecycle_mutex_);
  MetricsSample m;
  m.status = snapshot();
  m.wakeup = latency_buckets(runner_->stats().wakeup,
                             std::vector<double>(kWakeupBucketsUs.begin(), kWakeupBucketsUs.end()));
  m.faults_by_cause = faults_by_cause_;
  return m;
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
  // The metrics endpoint binds here too, before anything is powered (a port in use ends the start), and on
  // this thread after keep_off_cpu(): its HTTP thread inherits the affinity that keeps it off the loop's CPU.
  // It answers with an empty body until serve() below.
  if (params_.metrics.enabled)
    metrics_ = std::make_unique<MetricsEndpoint>(params_.metrics.host, params_.metrics.port);

  backend_ = std::make_unique<ObservedBackend>(config::make_backend(config_));
  physical_ = backend_->physical();
  run_state_ = std::make_unique<RunStateStore>(params_.state_directory, params_.control_socket.path.string());
  previous_run_ = run_state_->begin_run(std::string(backend_->name()), config_.file.string());
  bool arm_at_start = params_.start.arm;
  if (RunStateStore::ended_uncleanly(previous_run_)) {
    // The previous aero2d died without its stop path (crash, SIGKILL, systemd's watchdog): on a physical
    // bench, whatever it was doing, this start does not drive the plant until a person arms it. A simulated
    // plant starts afresh: nothing carries over from the crashed run but its record in status.
    const bool had_fault = previous_run_["fault"].is_object();
    spdlog::warn("the previous run (pid {}, started {}) ended without a clean stop{}{}{}",
                 previous_run_.value("pid", 0L), previous_run_.value("started_at", std::string("?")),
                 had_fault ? "; its last fault: " : "",
                 had_fault ? previous_run_["fault"].value("message", std::string()) : std::string(),
                 physical_ ? "; starting disarmed" : "");
    if (physical_) {
      arm_at_start = false;
      disarmed_cause_ = "the previous run ended without a clean stop: check the bench, then `aero2ctl arm`";
    }
  }
  if (physical_ && arm_at_start) {
    spdlog::warn(
        "daemon.arm_at_start is true on the physical backend {}: the controller drives the motors from the "
        "first tick",
        backend_->name());
  }
  if (physical_ && !config_.loop.safety.enabled) {
    spdlog::warn(
        "safety.enabled is false on the physical backend {}: no braking envelope; only the pitch trip stands "
        "between a controller and the mechanical stops (docs/safety.md)",
        backend_->name());
  }
  guard_ = std::make_unique<BackendGuard>(*backend_);
  try {
    backend_->configure();
  } catch (const hal::Error& e) {
    // No SDK, no device, no interface: nothing was powered. One line, and a code systemd does not retry.
    spdlog::error("backend unavailable: {}", e.what());
    run_state_->end_run(std::string("backend unavailable: ") + e.what(), kExitUnavailable);
    return kExitUnavailable;
  }
  log_configured();
  if (physical_) {
    // The bench is there: has this configuration been commissioned? Reports are keyed by the file's hash, so
    // an edited file needs a new one.
    try {
      const std::string hash = config::config_file_hash(config_.file);
      const bool matches = commissioning_report_matches(params_.state_directory, hash);
      commissioning_report_ = {{"path", commissioning_report_path(params_.state_directory, hash).string()},
                               {"matches", matches}};
      if (!matches) {
        spdlog::warn(
            "no passed commissioning report matches this configuration (hash {}, looked for {}): `arm` is "
            "refused until `aero2ctl commission` passes (or `aero2ctl arm --force`; docs/bench.md)",
            hash, commissioning_report_["path"].get<std::string>());
      }
    } catch (const std::exception& e) {
      spdlog::warn("cannot check the commissioning report: {}", e.what());
    }
    // arm_at_start is an arm like any other: not on an uncommissioned bench.
    const bool commissionable = dynamic_cast<hal::CommissioningAccess*>(&backend_->inner()) != nullptr;
    if (arm_at_start && commissionable &&
        !(commissioning_report_.is_object() && commissioning_report_.value("matches", false))) {
      spdlog::error(
          "daemon.arm_at_start refused: no passed commissioning report for this configuration; "
          "starting disarmed");
      arm_at_start = false;
    }
  }
  loop_ = std::make_unique<rt::ControlLoop>(config_.loop, *backend_, controllers_.slots, selected_);
  if (params_.telemetry.enabled)
    telemetry_ = std::make_unique<TelemetrySender>(params_.telemetry, controllers_.names);
  recorder_ =
      std::make_unique<SampleRecorder>(params_.record, controllers_.names, config_.loop.base_period_s);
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
    for (const auto& p : setup.problems) spdlog::warn("real-time degraded: {}", p);
  } catch (const rt::RealtimeSetupError& e) {
    spdlog::critical("fault: {}", e.what());
    return shutdown("real-time set-up refused", kExitFault);
  }
  // READY means the loop runs: wait for its first tick (a few ms; 1 s at most).
  for (int i = 0; i < 1000 && runner_->heartbeat() == 0 && !runner_->finished(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  server_->start();
  if (metrics_) metrics_->serve([this] { return metrics_sample(); });
  spdlog::info(
      "running: backend {}, controller {}, period {:.3f} ms, control socket {}, telemetry {}, metrics {}{}",
      backend_->name(), controllers_.names[selected_], config_.loop.base_period_s * 1e3,
      params_.control_socket.path.string(), telemetry_ ? telemetry_->destination() : "off",
      metrics_ ? "http://" + metrics_->address() + "/metrics" : "off",
      runner_->setup().degraded() ? " (real-time DEGRADED)" : "");
  notifier_.ready(status_line(snapshot()));

  // run: the main thread waits for a stop cause and feeds the systemd watchdog while the loop lives.
  LoopSupervisor supervisor(notifier_.watchdog_interval(), std::chrono::steady_clock::now());
  const auto poll_ms = supervisor.poll_interval();
  std::string cause;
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
        if (supervisor.feed_while_busy(std::chrono::steady_clock::now(), commissioning_active_.load()))
          notifier_.watchdog();
        continue;
      }
      lock.lock();
    }
    const auto now = std::chrono::steady_clock::now();
    if (signalled) {
      if (!stop_received_tick_) stop_received_tick_ = runner_->latest().sample.tick;
      runner_->request_stop();
      supervisor.stop_sent(now);
    }
    if ((fds[2].revents & POLLIN) != 0 && cause.empty()) {
      std::uint64_t v = 0;
      (void)!::read(stop_fd_, &v, sizeof v);
      cause = "stop command";
      runner_->request_stop();
      supervisor.stop_sent(now);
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
    // The identification experiment's next step (its end: disarm, close the recording, the sidecar).
    if (cause.empty()) advance_experiment();
    if (!cause.empty() && supervisor.stop_overdue(now)) {
      // The loop thread did not take its stop tick: it is stuck. Force the safe state from here and leave
      // without waiting for it (joining would hang); the race with a stuck thread is the lesser risk.
      spdlog::critical("fault: the loop thread did not stop within 1 s; forcing 0 V and amplifiers off");
      (void)backend_->write(hal::Command{0.0});
      backend_->deactivate();
      spdlog::default_logger()->flush();  // _Exit runs no destructors
      std::_Exit(kExitFault);
    }
    // Latched on purpose, or commissioning (its own thread drives the backend): the daemon is healthy and
    // must not be restarted by the systemd watchdog, though the heartbeat stands still.
    const auto actions = supervisor.observe(now, runner_->heartbeat(), latched_ || commissioning_ != nullptr);
    if (actions.feed_watchdog) notifier_.watchdog();  // only while the heartbeat advances (or held)
    if (actions.report_stall)
      spdlog::error("the loop heartbeat stopped advancing; the systemd watchdog is not fed");
    if (actions.publish_status) notifier_.status(status_line(snapshot()));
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
    {
      const std::lock_guard lock(lifecycle_mutex_);
      ++faults_by_cause_[hal::to_string(loop_->fault().code)];
    }
    spdlog::critical("fault: {}: {}", hal::to_string(loop_->fault().code), loop_->fault().message());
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
  metrics_.reset();  // a scrape in progress ends first (it takes lifecycle_mutex_, not held here)
  if (telemetry_) telemetry_->stop();
  recorder_->stop();
  conclude_experiment_at_exit();  // an experiment cut short by the stop gets its sidecar too

  const auto rec = recorder_->status();
  int result = code;
  if (recorder_->failed()) {
    spdlog::error("recording {}: {} samples lost{}{}", rec.path, rec.lost, rec.error.empty() ? "" : "; ",
                  rec.error);
    if (result == kExitOk) result = kExitRecordLoss;
  }
  nlohmann::json final_status = status_json(snapshot());
  final_status["exit"] = {{"cause", cause},
                          {"code", result},
                          {"last_loop_command_v", loop_last_command_},
                          {"amplifiers", backend_->amplifiers_enabled()}};
  {
    const std::lock_guard lock(lifecycle_mutex_);
    if (stop_received_tick_) final_status["exit"]["stop_received_tick"] = *stop_received_tick_;
  }
  std::printf("%s\n", final_status.dump().c_str());
  std::fflush(stdout);
  const auto wake = runner_->stats().wakeup.summary();
  spdlog::info(
      "stopped ({}): last loop command {:.3f} V, amplifiers {}; {} ticks, wake-up latency p50 {:.0f} p99 "
      "{:.0f} "
      "max {:.0f} us, {} overruns",
      cause, loop_last_command_, backend_->amplifiers_enabled() ? "ON" : "off", runner_->stats().ticks.load(),
      wake.p50_us, wake.p99_us, wake.max_us, runner_->stats().overruns.load());
  run_state_->end_run(cause, result);
  return result;
}

}  // namespace aero2::daemon
