// The loop core shared by every entry point (aero2-eval, the trainer's checks, aero2d): one base tick that
// reads the HAL, applies the safety layer, runs the selected controller when its period is due, holds its
// output in between (zero-order hold), writes the HAL and records a Sample.
//
// The loop owns timing-independent logic only; a clock (virtual or real) decides when tick() is called.
// tick() and the request_*() calls are real-time safe: no allocation, locking, logging or syscalls besides
// the backend's own I/O. Everything is allocated in the constructor.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/hal/backend.hpp"
#include "aero2/rt/safety_filter.hpp"

namespace aero2::rt {

struct LoopConfig {
  // The defaults are the loop facts' (controllers/include/aero2/controllers/loop_facts.hpp), written once.
  double base_period_s = ctl::LoopFacts{}.base_period_s;
  double voltage_limit = ctl::LoopFacts{}.voltage_limit;  // safety clamp on |u| (≤ the amplifier's limit)
  double pitch_limit_rad = ctl::LoopFacts{}.pitch_limit_rad;  // |θ| beyond this → 0 V and fault (soft limit)
  // After a switch into a controller that is not bumpless (Controller::bumpless()) the commanded voltage
  // moves towards its output by at most this rate until it has caught up (then the limit is released).
  // 0: no limit.
  double switch_slew_v_per_s = 200.0;
  // A `select` is taken only while the beam turns slower than this (measured over the last 20 ms); faster,
  // the loop refuses it and counts the refusal (Sample::select_refusals). A controller taking over a beam
  // faster than it ever drives it alone leaves the envelope it has alone: the paper MPC's braking is soft
  // (it overshoots an 80° step by 7.8° from 58.7°/s) and, taking over at 62°/s from a time-optimal
  // controller (issue 10 torture seed 1237), it overshot by 9.6°. 0: no guard. Arming is not guarded.
  double switch_max_rate_rad_s = 40.0 * 0.017453292519943295;
  // While the controller in charge brakes the beam at the voltage limit the guard is stricter: no controller
  // can brake harder, so a takeover can only weaken the braking (issue 10 torture seed 3114: the paper PPO
  // braked at +24 V a beam 4.6° past its reference and running away at 25°/s; the paper MPC took over, braked
  // at +6 V and stopped the beam 11.1° past it, 1.8° beyond the envelope of the controllers alone). 15°/s
  // is about two encoder quanta over the 20 ms window (0.18° each). 0: no stricter limit.
  double switch_max_braking_rate_rad_s = 15.0 * 0.017453292519943295;
  // The braking-envelope safety filter between every controller and the HAL (safety_filter.hpp,
  // docs/safety.md). The trip at pitch_limit_rad stays as the last resort behind it.
  SafetyConfig safety;
};

enum class LoopState : std::uint8_t {
  disarmed,  // amplifiers may be on, the loop writes 0 V, the controller does not run
  armed,     // the controller runs
  faulted,   // safe state reached: 0 V, backend deactivated; only a new configure leaves it
};

const char* to_string(LoopState s) noexcept;

// One tick's record, handed to non-RT consumers (evaluation, telemetry, recording) by value.
struct Sample {
  std::uint64_t tick = 0;
  double time_s = 0.0;
  double reference_rad = 0.0;
  double pitch_rad = 0.0;           // measured
  double truth_pitch_rad = 0.0;     // NaN on hardware
  double pitch_rate_rad_s = 0.0;    // hardware rate channel, NaN when absent
  double voltage = 0.0;             // commanded, after the safety clamp
  double controller_voltage = 0.0;  // the controller's output before the clamp (held between updates)
  std::array<double, 2> motor_current_a{};
  float read_us = 0.0F;     // compute time of backend.read()
  float control_us = 0.0F;  // compute time of controller.update(), 0 when it did not run this tick
  float write_us = 0.0F;    // compute time of backend.write()
  std::uint8_t controller_slot = 0;
  bool controller_ran = false;
  bool slew_limited = false;    // the command was held back by the post-switch slew limit this tick
  bool safety_limited = false;  // the safety filter changed the command this tick (docs/safety.md)
  std::uint64_t safety_interventions = 0;  // ticks the filter changed the command so far (all controllers)
  std::uint32_t select_refusals = 0;       // selects refused so far by the rate guard (LoopConfig)
  double refused_select_rate_rad_s = 0.0;  // the beam's rate at the last refusal
  bool refused_select_braking = false;     // the last refusal was the braking limit's
  ctl::UpdateStatus update_status = ctl::UpdateStatus::ok;
  LoopState state = LoopState::disarmed;
  hal::FaultCode fault = hal::FaultCode::none;
};

// A controller's period in base ticks: round(period / base period). Throws std::invalid_argument naming the
// controller when its period is not a whole multiple of the base period (the loop's constructor checks every
// controller with it; a caller may ask before it builds anything, as the Python module does). Not real-time
// safe.
std::uint64_t controller_period_ticks(const LoopConfig& config, const ctl::Controller& controller);

class ControlLoop {
 public:
  // controllers: every controller the operator may select, constructed and prepared by the caller; slot
  // `active` runs first. The loop does not own them.
  ControlLoop(const LoopConfig& config, hal::Backend& backend, std::span<ctl::Controller* const> controllers,
              std::size_t active);

  // One base tick at loop time tick·base_period. Returns the state after the tick. Real-time safe.
  LoopState tick(std::uint64_t tick, double reference_rad) noexcept;

  // Requests applied at the start of the next tick (any thread; lock-free).
  void request_arm(bool armed) noexcept { arm_request_.store(armed ? 1 : 0, std::memory_order_release); }
  void request_select(std::size_t slot) noexcept {
    select_request_.store(static_cast<int>(slot), std::memory_order_release);
  }
  // An operator or supervisor fault (signal, lost telemetry thread, watchdog): safe state at the next tick.
  void request_fault(hal::FaultCode code) noexcept {
    fault_request_.store(static_cast<int>(code), std::memory_order_release);
  }

  const Sample& last() const noexcept { return last_; }
  LoopState state() const noexcept { return state_; }
  std::size_t active_slot() const noexcept { return active_; }
  const ctl::Controller& controller(std::size_t slot) const { return *controllers_[slot]; }
  std::size_t controller_count() const noexcept { return controllers_.size(); }
  // The cause of a fault: the backend's, or the loop's own (pitch limit, controller error).
  const hal::Fault& fault() const noexcept { return fault_; }
  const LoopConfig& config() const noexcept { return config_; }
  std::uint64_t fallback_count() const noexcept { return fallbacks_; }
  std::uint64_t controller_period_ticks(std::size_t slot) const { return decimation_[slot]; }
  // Ticks in which the safety filter changed the command of the controller in `slot`. Any thread.
  std::uint64_t safety_interventions(std::size_t slot) const noexcept {
    return slot < controllers_.size() ? safety_counts_[slot].load(std::memory_order_relaxed) : 0;
  }
  const SafetyFilter& safety_filter() const noexcept { return safety_; }

 private:
  void enter_fault(hal::FaultCode code, const char* text) noexcept;
  // Holds a controller's output from this tick on (a fault or non-finite voltage enters the safe state).
  void hold_output(const ctl::ControlOutput& out, Sample& s) noexcept;
  void apply_requests(const ctl::ControlInput& input, std::uint64_t tick) noexcept;
  double slew_limited(double target, bool& limited) noexcept;
  // The beam's rate for the select guard: the hardware rate channel when there is one, otherwise the
  // difference of the measured pitch over rate_window_ ticks (0 until that much history exists).
  void remember_pitch(double pitch_rad) noexcept;
  double guard_rate_rad_s() const noexcept;

  LoopConfig config_;
  hal::Backend& backend_;
  std::vector<ctl::Controller*> controllers_;
  std::vector<std::uint64_t> decimation_;  // controller period in base ticks
  std::size_t active_ = 0;
  std::uint64_t phase_tick_ = 0;     // tick at which the active controller was (re)started
  std::uint64_t next_due_tick_ = 0;  // first tick at which the active controller's next update is due
  LoopState state_ = LoopState::disarmed;
  hal::Measurement meas_;
  hal::Fault fault_;
  Sample last_;
  double held_voltage_ = 0.0;  // controller output held between updates (before the clamp)
  double applied_voltage_ = 0.0;
  bool slewing_ = false;  // after a switch, until the command has caught up with the controller's output
  std::uint64_t fallbacks_ = 0;
  SafetyFilter safety_;
  std::uint64_t safety_total_ = 0;
  std::unique_ptr<std::atomic<std::uint64_t>[]> safety_counts_;  // per slot, read by status
  static constexpr std::size_t kPitchHistory = 64;
  // |applied voltage| at or above this fraction of LoopConfig::voltage_limit counts as at the limit.
  static constexpr double kSaturatedFraction = 0.99;
  std::array<double, kPitchHistory> pitch_history_{};  // ring buffer of measured pitches
  std::size_t history_next_ = 0;
  std::size_t history_count_ = 0;
  std::size_t rate_window_ = 1;  // ticks spanning ≈ 20 ms (≥ 1, < kPitchHistory)
  std::uint32_t select_refusals_ = 0;
  double refused_rate_rad_s_ = 0.0;
  bool refused_braking_ = false;
  std::atomic<int> arm_request_{-1};
  std::atomic<int> select_request_{-1};
  std::atomic<int> fault_request_{0};
};

}  // namespace aero2::rt
