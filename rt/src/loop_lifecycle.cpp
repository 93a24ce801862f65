#include "aero2/rt/loop_lifecycle.hpp"

#include <string>

namespace aero2::rt {

const char* to_string(LifecycleState s) noexcept {
  switch (s) {
    case LifecycleState::unconfigured:
      return "unconfigured";
    case LifecycleState::inactive:
      return "inactive";
    case LifecycleState::active:
      return "active";
    case LifecycleState::running:
      return "running";
    case LifecycleState::faulted:
      return "faulted";
  }
  return "unknown";
}

LoopLifecycle::LoopLifecycle(const LoopConfig& config, hal::Backend& backend,
                             std::span<ctl::Controller* const> controllers, std::size_t active,
                             ctl::ExecutionMode mode, Preparation preparation)
    : config_(config),
      backend_(backend),
      controllers_(controllers.begin(), controllers.end()),
      active_slot_(active),
      mode_(mode),
      prepared_(preparation == Preparation::already_prepared ? controllers.size() : 0) {
  if (controllers_.empty()) throw std::invalid_argument("loop lifecycle: no controller");
  if (active_slot_ >= controllers_.size())
    throw std::invalid_argument("loop lifecycle: active slot out of range");
}

LoopLifecycle::~LoopLifecycle() {
  // Every exit path of the program ends here at the latest: the run's thread stops first (its stop tick
  // commands 0 V), then the device is put in the safe state and released.
  if (state() == LifecycleState::running) (void)stop_realtime();
  runner_.reset();
  if (touched_) cleanup();
}

LifecycleState LoopLifecycle::state() const noexcept {
  return state_.load(std::memory_order_acquire);
}

void LoopLifecycle::require(bool allowed, const char* transition) const {
  if (allowed) return;
  throw LifecycleError(std::string("loop lifecycle: ") + transition + " refused in state " +
                       to_string(state()));
}

void LoopLifecycle::safe_state() noexcept {
  if (configured_) (void)backend_.write(hal::Command{0.0});
  backend_.deactivate();
}

void LoopLifecycle::configure() {
  const LifecycleState s = state();
  require(s == LifecycleState::unconfigured || s == LifecycleState::inactive || s == LifecycleState::faulted,
          "configure (needs unconfigured, inactive or faulted; deactivate an active backend first)");
  touched_ = true;
  configured_ = false;
  state_.store(LifecycleState::unconfigured, std::memory_order_release);
  try {
    backend_.configure();
    configured_ = true;
    // Each controller once, also across a configure that failed part-way.
    for (; prepared_ < controllers_.size(); ++prepared_) controllers_[prepared_]->prepare(mode_);
    // The previous loop stays readable (its fault, its counters) until the new one is built.
    loop_ = std::make_unique<ControlLoop>(config_, backend_, controllers_, active_slot_);
  } catch (...) {
    safe_state();
    throw;
  }
  state_.store(LifecycleState::inactive, std::memory_order_release);
}

void LoopLifecycle::activate() {
  require(state() == LifecycleState::inactive, "activate (needs inactive: configure first)");
  try {
    backend_.activate();
  } catch (...) {
    safe_state();
    throw;
  }
  state_.store(LifecycleState::active, std::memory_order_release);
}

void LoopLifecycle::request_arm(bool armed) {
  require(loop_ != nullptr, "arm (needs a configured loop)");
  if (armed) {
    const LifecycleState s = state();
    const bool active = s == LifecycleState::active ||
                        (s == LifecycleState::running && before_run_ == LifecycleState::active);
    require(active, "arm (the amplifiers are off: activate first)");
  }
  loop_->request_arm(armed);
}

VirtualRunResult LoopLifecycle::run_virtual(const ReferenceProfile& profile,
                                            const VirtualRunOptions& options) {
  require(state() == LifecycleState::active, "run (needs active: configure and activate first)");
  VirtualRunResult result = rt::run_virtual(*loop_, profile, options);
  // A fault tick has already reached the safe state (ControlLoop::enter_fault).
  if (result.faulted) state_.store(LifecycleState::faulted, std::memory_order_release);
  return result;
}

const RealtimeSetup& LoopLifecycle::start_realtime(ReferencePlayer& reference, const RealtimeParams& params,
                                                   std::span<TickSink* const> sinks, std::uint64_t stop_tick,
                                                   hal::SampleClock* clock, bool arm) {
  const LifecycleState s = state();
  require(s == LifecycleState::active || s == LifecycleState::inactive,
          "start of the real-clock run (needs inactive or active)");
  require(!arm || s == LifecycleState::active,
          "arm at the run's start (the amplifiers are off: activate first)");
  runner_.reset();  // the previous run's thread has been joined (state was not running)
  runner_ = std::make_unique<RealtimeRunner>(*loop_, reference, params, sinks, stop_tick);
  if (clock != nullptr) runner_->use_sample_clock(*clock);
  if (arm) loop_->request_arm(true);
  before_run_ = s;
  last_exit_ = RunnerExit::running;
  state_.store(LifecycleState::running, std::memory_order_release);
  try {
    return runner_->start();
  } catch (...) {
    // No tick ran (start() joins a thread it refused); the runner stays for its set-up report.
    last_exit_ = runner_->exit_reason();
    safe_state();
    state_.store(LifecycleState::inactive, std::memory_order_release);
    throw;
  }
}

void LoopLifecycle::request_stop() noexcept {
  if (runner_) runner_->request_stop();
}

void LoopLifecycle::after_run(RunnerExit exit) noexcept {
  last_exit_ = exit;
  // A fault tick reached the safe state on the loop thread; otherwise the stop tick commanded 0 V and the
  // backend is as the run found it.
  state_.store(exit == RunnerExit::faulted ? LifecycleState::faulted : before_run_,
               std::memory_order_release);
}

RunnerExit LoopLifecycle::join_realtime() {
  if (state() != LifecycleState::running) return last_exit_;
  const RunnerExit exit = runner_->join();
  after_run(exit);
  return exit;
}

RunnerExit LoopLifecycle::stop_realtime() {
  request_stop();
  return join_realtime();
}

void LoopLifecycle::deactivate() {
  require(state() != LifecycleState::running,
          "deactivate (a real-clock run owns the backend: stop it first)");
  safe_state();
  if (state() == LifecycleState::active) state_.store(LifecycleState::inactive, std::memory_order_release);
}

void LoopLifecycle::cleanup() {
  require(state() != LifecycleState::running, "cleanup (a real-clock run owns the backend: stop it first)");
  safe_state();
  backend_.cleanup();
  configured_ = false;
  touched_ = false;
  state_.store(LifecycleState::unconfigured, std::memory_order_release);
}

void LoopLifecycle::force_safe_state() noexcept {
  (void)backend_.write(hal::Command{0.0});
  backend_.deactivate();
}

ControlLoop& LoopLifecycle::loop() {
  require(loop_ != nullptr, "access to the loop (configure first)");
  return *loop_;
}

const ControlLoop& LoopLifecycle::loop() const {
  require(loop_ != nullptr, "access to the loop (configure first)");
  return *loop_;
}

const RealtimeRunner& LoopLifecycle::runner() const {
  require(runner_ != nullptr, "access to the real-clock runner (start_realtime first)");
  return *runner_;
}

}  // namespace aero2::rt
