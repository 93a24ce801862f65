// aero2d's process: owns the plant. Wires the HAL backend, every controller and the loop core from the
// configuration, runs the loop on the real-time thread, streams telemetry, records, serves the control
// socket, talks to systemd, and always leaves the plant safe.
//
// Lifecycle: configure → activate → run → deactivate. On SIGTERM/SIGINT/SIGHUP, the `stop` command and at
// --duration the loop's last tick commands 0 V; then the backend is deactivated (amplifiers off), telemetry
// and the recording are flushed and run() returns 0. Set-up failures and, on the simulated bench, a loop
// fault end the same way with the cause printed and a non-zero code.
//
// Physical backends (hal::Backend::physical(): aero2, can) differ (docs/daemon.md "Physical backends"):
// they start disarmed with the amplifiers off (activate() runs at the first `arm`), and a loop fault is
// LATCHED: the loop thread ends in the safe state (0 V, amplifiers off, LED fault colour), the daemon stays
// up, status names the cause, `arm` is refused until `reset` (which configures the backend again and
// restarts the loop disarmed). A start after a run that did not stop cleanly (crash, kill, systemd
// watchdog) is disarmed on every backend and shows that run's fault (RunStateStore).
//
// The service's concerns live in separate files: the control socket's command table and handlers
// (control_commands.hpp, plant_commands.cpp), the status as a function of a snapshot (status_report.hpp),
// the main thread's supervision decisions (loop_supervisor.hpp), the lifecycle transitions of a physical
// backend — latch, reset, arm, commissioning — (plant_lifecycle.cpp), and the wiring here
// (plant_service.cpp). The controllers come from the one controller-set builder aero2-eval uses too
// (controller_registry.hpp).
//
// Not real-time safe (the RT work is inside rt::RealtimeRunner).
#pragma once

#include <chrono>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "aero2/controllers/identification_controller.hpp"
#include "aero2/daemon/commissioning.hpp"
#include "aero2/daemon/control_socket_server.hpp"
#include "aero2/daemon/metrics_endpoint.hpp"
#include "aero2/daemon/observed_backend.hpp"
#include "aero2/daemon/run_state_store.hpp"
#include "aero2/daemon/sample_recorder.hpp"
#include "aero2/daemon/service_notifier.hpp"
#include "aero2/daemon/status_report.hpp"
#include "aero2/daemon/telemetry_sender.hpp"
#include "aero2/rt/loop_lifecycle.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/daemon_config.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::daemon {

// Exit codes of aero2d (docs/daemon.md).
inline constexpr int kExitOk = 0;     // requested stop: signal, `stop`, --duration
inline constexpr int kExitFault = 1;  // loop fault, real-time set-up refused with rt.require, runtime error
inline constexpr int kExitUsage = 2;  // bad command line or configuration (one line: file:line:col: key: ...)
inline constexpr int kExitRecordLoss = 3;  // stopped as requested, but the recording lost samples or failed
// The backend could not be configured: no Quanser SDK (libhil), no device, no CAN interface. Not restarted by
// systemd (RestartPreventExitStatus=2 4): udev starts the unit again when the bench is plugged in.
inline constexpr int kExitUnavailable = 4;

struct ServiceOptions {
  std::optional<std::filesystem::path> control_socket;  // overrides control_socket.path
  std::optional<std::string> telemetry;  // HOST:PORT, overrides telemetry.host/port, enables it
  std::optional<double> duration_s;      // stop after this much loop time
};

class PlantService final : public ControlRequestHandler, public rt::TickSink {
 public:
  // Applies the options to the configuration; throws std::invalid_argument for a bad --telemetry.
  PlantService(config::SystemConfig config, const ServiceOptions& options);
  ~PlantService();

  // The whole lifecycle. signal_fd: a signalfd for the stop signals (blocked in every thread). Returns the
  // exit code; prints the cause of any failure to stderr and the final status as one JSON line to stdout.
  int run(int signal_fd);

  nlohmann::json handle(const nlohmann::json& request, AppliedCheck& applied) noexcept override;
  void on_tick(const rt::TickRecord& record) noexcept override;

 private:
  // PlantService::run's steps, in order; each comment in plant_service.cpp names its lifecycle transition.
  struct StartPlan {
    bool arm = false;                    // daemon.arm_at_start, unless the start must be disarmed
    std::optional<std::size_t> profile;  // daemon.start_profile
  };
  StartPlan prepare_controllers();
  void bind_endpoints();
  void open_backend(StartPlan& plan);
  bool configure_backend();  // false: the backend is unavailable (kExitUnavailable)
  void check_commissioning(StartPlan& plan);
  bool start_run(const StartPlan& plan);  // false: the real-time set-up was refused
  void announce_running();
  std::string supervise(int signal_fd);
  // A stop signal read from the signalfd: the stop's cause (the first one only). True when it is new.
  bool take_signal(int signal_fd, std::string& cause);
  // The loop thread has finished: true when the daemon ends; false when a fault was latched (physical) or
  // commissioning stopped it on purpose.
  bool run_ended(const std::string& cause);
  [[noreturn]] void force_safe_state_and_exit();
  int finish(std::string cause);
  void wait_for_first_tick() const;
  hal::SampleClock* sample_clock();
  // The loop and the real-clock run, owned by lifecycle_ (the caller holds lifecycle_mutex_ where another
  // thread may replace them).
  rt::ControlLoop& loop() { return lifecycle_->loop(); }
  const rt::ControlLoop& loop() const { return lifecycle_->loop(); }
  const rt::RealtimeRunner& runner() const { return lifecycle_->runner(); }

  void build_controllers();
  void build_profiles();
  // Everything the status shows, copied; the caller holds lifecycle_mutex_ (or no other thread runs).
  StatusSnapshot snapshot() const;
  // One Prometheus scrape's data: snapshot() plus the wake-up histogram and the fault counts. Takes
  // lifecycle_mutex_ itself (the metrics endpoint's HTTP thread; never the RT thread).
  MetricsSample metrics_sample() const;
  nlohmann::json handle_checked(const nlohmann::json& request);
  void reply_when_applied(AppliedCheck applied);
  int shutdown(const std::string& cause, int code);

  // The commands' handlers (plant_commands.cpp), after the table has checked the request's fields.
  nlohmann::json set_reference(double deg);
  nlohmann::json run_profile(const std::string& name);
  nlohmann::json select(const std::string& name, bool forced);
  // arm on a physical backend: refused without a passed commissioning report for this configuration's
  // hash, unless forced (logged, shown in status.commissioning.report.forced_arms).
  nlohmann::json arm(bool arm, bool forced);
  nlohmann::json stop();
  // Both are requests to the recorder's writer thread: the reply waits for it without blocking
  // (AppliedCheck).
  nlohmann::json record(const std::string& file, const std::string& format);
  nlohmann::json record_stop();

  // Physical backends (all three: the caller holds lifecycle_mutex_; the loop thread has ended or is
  // stopped here). latch_fault(): the loop ended faulted: remember and report the cause, keep serving.
  void latch_fault(const std::string& code, const std::string& message);
  // Stops the loop thread (its stop tick commands 0 V) and starts a new real-clock run on the same loop (a
  // reset configures the lifecycle first: a new loop; a faulted loop stays faulted); arms it at its first
  // tick when arm. Returns "" or the reason it could not start.
  std::string restart_runner(bool arm);
  // Stops the loop thread for a restart (its stop tick commands 0 V) and waits for it.
  void stop_runner_for_restart();
  nlohmann::json arm_physical();
  nlohmann::json reset_fault();
  // aero2ctl commission: {"cmd":"commission","step":"begin"|<step>|"finish"|"abort"} (commissioning.hpp).
  nlohmann::json commission(const std::string& step);
  // Ends commissioning: the session stops (0 V), the backend is configured again, the loop restarts disarmed.
  std::string end_commissioning();
  // aero2ctl identify: {"cmd":"identify","plan":NAME} (plant_identify.cpp, docs/identification.md). Starts
  // a recording identify-<UTC time>.csv in record.directory, then the `identify` controller with the plan.
  nlohmann::json identify(const std::string& plan);
  // The experiment's steps, each taken when the last one is done (the caller holds lifecycle_mutex_; the
  // main thread calls it every poll, the identify reply's check too): the recording open → the controller
  // selected (and, on the simulated plant, the loop armed) → the plan played → the loop disarmed (0 V) and
  // the previous controller selected again → the recording closed → the sidecar written.
  void advance_experiment();
  // The experiment ends: "completed", "stopped" (disarmed, `stop`, a signal) or "fault" (with its cause).
  // With loop_alive the loop is disarmed and the previous controller selected again.
  void end_experiment(const std::string& ended, const std::string& fault, bool loop_alive);
  // `<recording>.ident.json` beside the recording (ident-interface: temp file + rename). Returns its path or
  // throws std::runtime_error.
  std::filesystem::path write_experiment_sidecar();
  // The recording is closed: the outcome for status, and the sidecar.
  void conclude_experiment(const std::string& recording_error);
  // The exit path (the loop thread and the recorder have stopped): an experiment still running ends
  // "stopped" (or "fault", or "completed" when its last tick was played) and gets its sidecar.
  void conclude_experiment_at_exit();
  nlohmann::json experiment_status() const;

  // After every configure: what the aero2 backend went on after (the LED's refused expiration state) as a
  // warning, the level check's angle as info (hal/ does not log).
  void log_configured() const;

  config::SystemConfig config_;
  DaemonParams params_;
  std::uint64_t stop_tick_ = rt::RealtimeRunner::kNoStopTick;
  ServiceNotifier notifier_;
  std::chrono::steady_clock::time_point started_;
  int stop_fd_ = -1;  // eventfd: the `stop` command wakes the main thread

  config::ControllerSet
      controllers_;  // every configured controller that built; the selected one first to fail
  std::size_t selected_ = 0;

  // Declaration order is destruction order in reverse: the server stops first, then the lifecycle joins
  // the loop thread and puts the backend in its safe state (0 V, amplifiers off, released), then the
  // consumers stop.
  std::unique_ptr<ObservedBackend> backend_;
  std::unique_ptr<rt::ReferencePlayer> reference_;
  std::unique_ptr<TelemetrySender> telemetry_;
  std::unique_ptr<SampleRecorder> recorder_;
  // configure → activate → run → deactivate → cleanup of backend_ and the loop over controllers_
  // (rt::LoopLifecycle): the loop, the real-clock runner, the safe state on every fault path.
  std::unique_ptr<rt::LoopLifecycle> lifecycle_;
  std::unique_ptr<ControlSocketServer> server_;
  std::unique_ptr<MetricsEndpoint> metrics_;  // metrics.listen; destroyed first (its scrapes read the rest)

  std::atomic<bool> stop_requested_{false};
  AppliedCheck pending_check_;  // set by handle_checked() for a reply that waits for the loop (server thread)

  // Serialises the control thread's requests with the main thread: a `reset` or the first `arm` on a
  // physical backend replaces the run (and the loop); everything that reads them holds this.
  mutable std::mutex lifecycle_mutex_;
  bool physical_ = false;
  bool latched_ = false;  // physical backend: a fault is latched until `reset`
  nlohmann::json latched_fault_;
  std::map<std::string, std::uint64_t> faults_by_cause_;  // every loop fault since start (aero2_faults_total)
  std::unique_ptr<RunStateStore> run_state_;
  nlohmann::json previous_run_;  // what the previous run left (null: none)
  // Why the loop started disarmed when it is not the plain "nobody armed it yet" (status's not_moving);
  // cleared by the first arm. Main thread.
  std::string disarmed_cause_;
  // Records of a restarted loop thread continue the previous ones (on_tick). Written only while no loop
  // thread runs (the next thread's start orders them before its first tick).
  std::uint64_t seq_offset_ = 0;
  std::uint64_t tick_offset_ = 0;
  std::atomic<bool> runner_restarting_{false};  // the stop tick being taken is a restart's, not the end
  std::unique_ptr<CommissioningSession> commissioning_;
  std::atomic<bool> commissioning_active_{false};  // read by the main loop without the lock
  nlohmann::json commissioning_report_;            // {"path", "matches"} for status
  double loop_last_command_ =
      0.0;  // the last voltage the loop itself wrote, read after the loop thread ended
  // The loop's last published tick when the first stop cause (`stop`, a signal) was taken, under
  // lifecycle_mutex_: the final status reports it, so that "0 V at the next tick" is checked by tick numbers.
  std::optional<std::uint64_t> stop_received_tick_;

  // The identification experiment (plant_identify.cpp); all under lifecycle_mutex_.
  struct Experiment {
    enum class Phase { opening, starting, running, tail, closing } phase = Phase::opening;
    std::string plan;
    std::size_t plan_index = 0;
    std::string recording;  // the file name in `directory`
    std::filesystem::path directory;
    std::string started_at;
    std::size_t previous_slot = 0;
    std::uint64_t ticket = 0;  // the recorder's request being waited for
    std::uint32_t select_refusals = 0;
    std::uint64_t safety_before = 0;
    std::uint64_t first_tick = 0, last_tick = 0;
    std::uint64_t played = 0;
    std::string ended, fault;
    std::chrono::steady_clock::time_point tail_until;
  };
  ctl::IdentificationController* identify_ = nullptr;  // in controllers_, or null when it did not build
  std::size_t identify_slot_ = 0;
  std::optional<Experiment> experiment_;
  nlohmann::json last_experiment_;  // the last one's outcome for status (null: none yet)
};

}  // namespace aero2::daemon
