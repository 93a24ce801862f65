// The one owner of a control loop's life, for every program that runs one (aero2-eval and the Python module
// through eval::run_protocol_segment, aero2-mpc-bench, aero2d), after ros2_control's controller manager:
// the framework, not each program, runs the transitions, in order, and every fault path in them ends in the
// same safe state.
//
//   unconfigured ──configure()──► inactive ──activate()──► active ──deactivate()──► inactive
//        ▲                          │  ▲                     │
//        └────────cleanup()─────────┘  └──── start_realtime() / run_virtual() (from active; start_realtime()
//                                           also from inactive: a physical bench's loop runs disarmed at 0 V
//                                           with the amplifiers off until a person arms it)
//   a fault in a tick (the loop's safe state) ──► faulted: 0 V, amplifiers off, the cause in loop().fault();
//   configure() (a reset) or cleanup() leave it.
//
// | transition         | does                                                          | RT-safe       |
// |--------------------|---------------------------------------------------------------|---------------|
// | configure()        | backend.configure(); each controller's prepare(mode), once;   | no, may throw |
// |                    | a new ControlLoop (its checks: periods on the base grid, ...) |               |
// | activate()         | backend.activate(): amplifiers on                             | no, may throw |
// | request_arm/_stop  | the loop's and the runner's lock-free requests                | yes, any thread |
// | run_virtual()      | rt::run_virtual: the ticks under the virtual clock            | its ticks     |
// | start_realtime()   | rt::RealtimeRunner: the ticks on the SCHED_FIFO thread        | its ticks     |
// | stop/join_realtime | the stop tick (0 V) and the join                              | no            |
// | deactivate()       | 0 V written, backend.deactivate(): amplifiers off             | no            |
// | cleanup()          | the safe state, then backend.cleanup(): the device released   | no            |
// | force_safe_state() | 0 V and amplifiers off from outside a stuck loop thread       | yes, any thread |
//
// A transition asked for in a state that does not allow it (a run before activate(), activate() while a
// real-clock run owns the backend, ...) throws LifecycleError and changes nothing. A transition that fails
// (the backend's configure or activate, a controller's prepare, the loop's checks, the runner's set-up)
// first puts the plant in the safe state — 0 V written where the device was configured, then
// backend.deactivate() — and then rethrows the cause unchanged, so a program still tells its causes apart
// (aero2d: hal::Error from configure means "backend unavailable"). The destructor ends a run still going and
// cleans up: the owner is also the guard of the plant on every exit path.
//
// The lifecycle owns neither the backend nor the controllers (the program builds them: system/'s factories,
// a Python callable, a benchmark's own MPC), only the ControlLoop and the real-clock runner over them; they
// must outlive it. It lives in rt/ because it needs nothing of the configuration file: like the controller
// manager it works on the interfaces (hal::Backend, ctl::Controller) that system/ builds from the file.
//
// Not thread-safe as a whole: the transitions come from one thread (or under the program's own lock, as
// aero2d's lifecycle_mutex_); the requests and the const accessors' atomics may come from any thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <stdexcept>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/hal/backend.hpp"
#include "aero2/hal/sample_clock.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/realtime_runner.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/rt/virtual_run.hpp"

namespace aero2::rt {

enum class LifecycleState : std::uint8_t {
  unconfigured,  // not configured yet, after cleanup(), or after a configure() that failed
  inactive,      // configured: 0 V, amplifiers off, the loop built and disarmed
  active,        // amplifiers on: the loop may be armed
  running,       // a real-clock run's thread owns the loop and the backend (start_realtime .. stop_realtime)
  faulted,       // a fault ended a run: 0 V, amplifiers off, its cause in loop().fault()
};

const char* to_string(LifecycleState s) noexcept;

// A transition out of order. Nothing was done.
class LifecycleError : public std::logic_error {
 public:
  using std::logic_error::logic_error;
};

// Whether the controllers still need their prepare(mode): aero2d's controller set is prepared by its
// builder (config::build_controller_set, which leaves a controller out when its prepare fails), every
// other caller hands over unprepared controllers and the first configure() prepares them.
enum class Preparation : std::uint8_t { by_lifecycle, already_prepared };

class LoopLifecycle {
 public:
  // controllers: every controller the loop may select (slot order), `active` runs first. Nothing is touched
  // until configure(). Throws std::invalid_argument for an empty set or an active slot out of range.
  LoopLifecycle(const LoopConfig& config, hal::Backend& backend,
                std::span<ctl::Controller* const> controllers, std::size_t active, ctl::ExecutionMode mode,
                Preparation preparation = Preparation::by_lifecycle);
  ~LoopLifecycle();
  LoopLifecycle(const LoopLifecycle&) = delete;
  LoopLifecycle& operator=(const LoopLifecycle&) = delete;

  // From unconfigured, inactive or faulted (configuring again is a reset: the device afresh, a new loop,
  // disarmed). Controllers are prepared at the first configure only (ctl::Controller has no inverse of
  // prepare: its threads end with it).
  void configure();
  // From inactive.
  void activate();

  // Arms (from active, or a real-clock run on an active backend) or disarms (whenever there is a loop) at
  // the loop's next tick. Throws LifecycleError when arming without activated amplifiers.
  void request_arm(bool armed);

  // The whole profile under the virtual clock, armed at tick 0 (rt::run_virtual). From active; a fault in a
  // tick leaves the lifecycle faulted.
  VirtualRunResult run_virtual(const ReferenceProfile& profile, const VirtualRunOptions& options = {});

  // Starts the real-clock runner (rt::RealtimeRunner) over the loop: from active, or from inactive
  // (disarmed, 0 V, amplifiers off; arm must be false). arm: armed at its first tick. clock: the board that
  // paces the loop when params.clock is hardware. A previous run's runner is replaced (its statistics go
  // with it). A set-up that fails (RealtimeSetupError with params.require, ...) is rethrown after the safe
  // state, with the runner kept for its set-up report.
  const RealtimeSetup& start_realtime(ReferencePlayer& reference, const RealtimeParams& params,
                                      std::span<TickSink* const> sinks,
                                      std::uint64_t stop_tick = RealtimeRunner::kNoStopTick,
                                      hal::SampleClock* clock = nullptr, bool arm = false);
  // The real-clock run's stop tick (0 V) at its next tick. Any thread, async-signal-safe; no-op without one.
  void request_stop() noexcept;
  // Waits for the real-clock run to end (join_realtime) or asks it to and waits (stop_realtime); returns
  // why it ended. Without a run going, returns how the last one ended. A run that faulted leaves the
  // lifecycle faulted.
  RunnerExit join_realtime();
  RunnerExit stop_realtime();

  // 0 V and amplifiers off. From any state but running (from faulted it repeats the safe state, in case a
  // write of the fault tick failed); active → inactive.
  void deactivate();
  // The safe state, then the device released. From any state but running.
  void cleanup();
  // 0 V and amplifiers off from outside, whatever the state: for a loop thread that did not take its stop
  // tick (aero2d's 1-s deadline, then _Exit). Races with that thread; the lesser risk. Real-time safe.
  void force_safe_state() noexcept;

  LifecycleState state() const noexcept;
  bool has_loop() const noexcept { return loop_ != nullptr; }
  // The loop of the last configure() (kept after a fault, a failed re-configure and cleanup, for its fault
  // and counters). Throws LifecycleError before the first configure().
  ControlLoop& loop();
  const ControlLoop& loop() const;
  bool has_runner() const noexcept { return runner_ != nullptr; }
  // The last real-clock run's runner (its record, statistics, set-up). Throws LifecycleError before the
  // first start_realtime().
  const RealtimeRunner& runner() const;
  const LoopConfig& config() const noexcept { return config_; }
  hal::Backend& backend() noexcept { return backend_; }

 private:
  // The one safe state of every fault path: 0 V where the device is configured, then deactivate().
  void safe_state() noexcept;
  void require(bool allowed, const char* transition) const;
  void after_run(RunnerExit exit) noexcept;

  LoopConfig config_;
  hal::Backend& backend_;
  std::vector<ctl::Controller*> controllers_;
  std::size_t active_slot_;
  ctl::ExecutionMode mode_;
  std::size_t prepared_;  // controllers_[0 .. prepared_) have had their prepare(mode_)
  std::atomic<LifecycleState> state_{LifecycleState::unconfigured};
  LifecycleState before_run_ = LifecycleState::unconfigured;  // what a real-clock run returns to
  bool configured_ = false;  // backend.configure() succeeded since the last cleanup(): 0 V may be written
  bool touched_ = false;     // configure() was called since the last cleanup(): the destructor cleans up
  std::unique_ptr<ControlLoop> loop_;
  std::unique_ptr<RealtimeRunner> runner_;
  RunnerExit last_exit_ = RunnerExit::running;
};

}  // namespace aero2::rt
