// The controller interface. Controllers know nothing about the HAL: the loop gives them the measured pitch
// and the reference at their own period and holds their output (zero-order hold) in between.
//
// Real-time rules: configure-time work (gain synthesis, solver set-up, loading a policy) happens in the
// constructor or in prepare(); reset() and update() are real-time safe — no allocation, locking, logging or
// syscalls — because the loop calls them on the RT thread (reset() at activation and when the operator
// switches controllers, track() every tick in which the controller does not run).
//
// Tracking mode (bumpless transfer under repeated switches): every configured controller that is not the
// one running — inactive, or all of them while the loop is disarmed — is given each tick's measured pitch
// and the voltage actually applied, so that its observer, integrator, rate filter and observation history
// follow the plant. reset() then takes over from that state: the first update continues the controller's
// own law from what the plant is doing, instead of re-deriving a state from one measurement (which, repeated
// at every tick, holds the applied voltage open-loop and lets the beam drift: issue 10).
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <string_view>

namespace aero2::ctl {

// How the loop drives the controller. Controllers with a slow solve (MPC) use it to decide between solving
// inline (virtual clock: deterministic) and solving on a worker thread (real clock); both apply the result at
// the same point so that an evaluation measures what the daemon does.
enum class ExecutionMode : std::uint8_t { virtual_clock, real_time };

struct ControlInput {
  double time_s = 0.0;            // loop time
  double reference_rad = 0.0;     // r
  double pitch_rad = 0.0;         // measured (quantised) pitch θ
  double pitch_rate_rad_s = 0.0;  // a hardware rate channel, NaN when there is none
  double applied_voltage = 0.0;   // what the loop actually applied last tick, after the safety clamp
  // track() only: the voltage the loop commanded in this very tick (after the clamp and slew limit), held
  // until the next tick. update() and reset() get NaN.
  double command_voltage = std::numeric_limits<double>::quiet_NaN();
};

enum class UpdateStatus : std::uint8_t {
  ok,
  fallback,  // a degraded but safe law was used (e.g. MPC's solver missed its deadline); counted, not fatal
  fault,     // the controller cannot produce a safe output: the loop goes to the safe state
};

// The status as telemetry and recordings spell it.
constexpr const char* to_string(UpdateStatus s) noexcept {
  switch (s) {
    case UpdateStatus::ok:
      return "ok";
    case UpdateStatus::fallback:
      return "fallback";
    case UpdateStatus::fault:
      return "fault";
  }
  return "unknown";
}

// A controller whose previous output differs from input.applied_voltage by more than this was held back by
// the loop (the safety filter, docs/safety.md): its integrator must not wind up against that.
inline constexpr double kHeldTolerance = 1e-6;

struct ControlOutput {
  double voltage = 0.0;
  UpdateStatus status = UpdateStatus::ok;
};

class Controller {
 public:
  virtual ~Controller() = default;
  Controller() = default;
  Controller(const Controller&) = delete;
  Controller& operator=(const Controller&) = delete;

  virtual std::string_view name() const noexcept = 0;
  // The controller's own update period; the loop runs it every round(period / base period) ticks.
  virtual double period_s() const noexcept = 0;

  // Not real-time safe: called once before activation (start worker threads, warm up the solver).
  virtual void prepare(ExecutionMode /*mode*/) {}

  // Re-initialises the internal state from the current situation, bumplessly: where the law allows, the
  // first update after reset() reproduces input.applied_voltage. Real-time safe.
  virtual void reset(const ControlInput& input) noexcept = 0;

  // One update at the controller's period. Real-time safe.
  virtual ControlOutput update(const ControlInput& input) noexcept = 0;

  // Tracking mode: called at the end of every base tick in which this controller did not run, with that
  // tick's measurement, input.applied_voltage as update() would get it and input.command_voltage, what the
  // loop commanded in this tick. Must be cheap (a 2-ms tick calls it for every inactive controller: no
  // solve). Real-time safe. The default keeps no state.
  virtual void track(const ControlInput& /*input*/) noexcept {}

  // Whether a switch into this controller is bumpless: its first update after reset() reproduces the
  // applied voltage. False (e.g. a PPO policy without the integral term) means a switch moves the voltage;
  // the daemon refuses such a switch on a physical backend unless the request forces it.
  virtual bool bumpless() const noexcept { return true; }

  // Called by the loop in every armed tick in which the active controller is not due: a controller whose
  // output arrives asynchronously (an external process, external_controller.hpp) sets `output` and returns
  // true to have the loop hold a new voltage from this tick on (status fallback is counted like update()'s).
  // Real-time safe. The default has nothing new: the loop keeps holding the last update's output.
  virtual bool poll(const ControlInput& /*input*/, ControlOutput& /*output*/) noexcept { return false; }

  // Counters for the evaluation summary and telemetry.
  virtual std::uint64_t fallback_count() const noexcept { return 0; }

  // A short description of a degraded condition for status (e.g. "controller process disconnected", with
  // counts); empty when all is well. Thread-safe: status reads it from another thread. Not real-time safe
  // (it may build a string): never called by the loop.
  virtual std::string condition() const { return {}; }
};

}  // namespace aero2::ctl
