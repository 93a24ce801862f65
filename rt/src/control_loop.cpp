#include "aero2/rt/control_loop.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

#include "aero2/controllers/loop_facts.hpp"

namespace aero2::rt {

namespace {

// steady_clock reads CLOCK_MONOTONIC through the vDSO: no syscall, safe on the RT thread.
using TimingClock = std::chrono::steady_clock;

float micros_since(TimingClock::time_point start, TimingClock::time_point end) {
  return std::chrono::duration<float, std::micro>(end - start).count();
}

}  // namespace

const char* to_string(LoopState s) noexcept {
  switch (s) {
    case LoopState::disarmed:
      return "disarmed";
    case LoopState::armed:
      return "armed";
    case LoopState::faulted:
      return "faulted";
  }
  return "unknown";
}

ControlLoop::ControlLoop(const LoopConfig& config, hal::Backend& backend,
                         std::span<ctl::Controller* const> controllers, std::size_t active)
    : config_(config),
      backend_(backend),
      controllers_(controllers.begin(), controllers.end()),
      active_(active),
      safety_(config.safety, config.base_period_s, config.voltage_limit),
      safety_counts_(std::make_unique<std::atomic<std::uint64_t>[]>(controllers.size())) {
  if (controllers_.empty()) throw std::invalid_argument("control loop: no controller");
  if (active_ >= controllers_.size()) throw std::invalid_argument("control loop: active slot out of range");
  if (!(config_.base_period_s > 0.0)) throw std::invalid_argument("control loop: base period must be > 0");
  if (!(config_.switch_slew_v_per_s >= 0.0))
    throw std::invalid_argument("control loop: switch slew limit must be ≥ 0");
  if (!(config_.switch_max_rate_rad_s >= 0.0))
    throw std::invalid_argument("control loop: switch rate guard must be ≥ 0");
  if (!(config_.switch_max_braking_rate_rad_s >= 0.0))
    throw std::invalid_argument("control loop: switch braking-rate guard must be ≥ 0");
  // 20 ms: long enough that the encoder's quantum (0.18° at 2,048 counts) is a few °/s of rate, short
  // enough to follow the beam's fastest swings.
  rate_window_ = std::clamp<std::size_t>(static_cast<std::size_t>(std::lround(0.02 / config_.base_period_s)),
                                         1, kPitchHistory - 1);
  for (const auto* c : controllers_) {
    const std::uint64_t n = ctl::whole_ticks(c->period_s(), config_.base_period_s);
    if (n == 0) {
      throw std::invalid_argument(
          "controller '" + std::string(c->name()) + "': period " + std::to_string(c->period_s()) +
          " s is not a whole multiple of the base period " + std::to_string(config_.base_period_s) + " s");
    }
    decimation_.push_back(n);
  }
}

void ControlLoop::enter_fault(hal::FaultCode code, const char* text) noexcept {
  if (state_ == LoopState::faulted) return;
  fault_.set(code, "%s", text);
  state_ = LoopState::faulted;
  held_voltage_ = 0.0;
  applied_voltage_ = 0.0;
  slewing_ = false;
  // The safe state is reached in this tick: 0 V, then amplifiers off.
  (void)backend_.write(hal::Command{0.0});
  backend_.deactivate();
}

void ControlLoop::apply_requests(const ctl::ControlInput& input, std::uint64_t tick) noexcept {
  const int select = select_request_.exchange(-1, std::memory_order_acq_rel);
  const bool switch_wanted = select >= 0 && static_cast<std::size_t>(select) < controllers_.size() &&
                             static_cast<std::size_t>(select) != active_;
  // The guard applies to a takeover: armed (disarmed, the new controller starts at arm).
  const bool guarded = switch_wanted && state_ == LoopState::armed;
  const double rate = guarded ? guard_rate_rad_s() : 0.0;
  const bool too_fast = config_.switch_max_rate_rad_s > 0.0 && std::abs(rate) > config_.switch_max_rate_rad_s;
  // Braking at the voltage limit: no controller can brake harder, a takeover can only brake less.
  const bool braking_at_limit = input.applied_voltage * rate < 0.0 &&
                                std::abs(input.applied_voltage) >= kSaturatedFraction * config_.voltage_limit;
  const bool too_fast_braking = braking_at_limit && config_.switch_max_braking_rate_rad_s > 0.0 &&
                                std::abs(rate) > config_.switch_max_braking_rate_rad_s;
  if (guarded && (too_fast || too_fast_braking)) {
    // Refused, not deferred: the client's reply says so and it asks again when the beam is slower.
    ++select_refusals_;
    refused_rate_rad_s_ = rate;
    refused_braking_ = !too_fast;
  } else if (switch_wanted) {
    active_ = static_cast<std::size_t>(select);
    if (state_ == LoopState::armed) {
      // The new controller continues from the state it tracked (controller.hpp).
      controllers_[active_]->reset(input);
      phase_tick_ = next_due_tick_ = tick;  // the new controller updates in this very tick
      // The slew limit stands in for the bumplessness a controller lacks (the paper PPO policy: its first
      // output is whatever the policy says, at rest too). A bumpless controller reproduces the applied
      // voltage at rest and in motion applies its own law for the tracked state; limiting that only delays
      // what it would do alone, its braking included: issue 10 seed 1020, LQI taking over from the paper
      // PPO at +24 V with the beam at 60°/s, needed 240 ms to reach −24 V and overshot its own envelope
      // by 6.5°.
      slewing_ = config_.switch_slew_v_per_s > 0.0 && !controllers_[active_]->bumpless();
    }
  }
  const int arm = arm_request_.exchange(-1, std::memory_order_acq_rel);
  if (arm == 1 && state_ == LoopState::disarmed) {
    controllers_[active_]->reset(input);
    state_ = LoopState::armed;
    phase_tick_ = next_due_tick_ = tick;  // the new controller updates in this very tick
  } else if (arm == 0 && state_ == LoopState::armed) {
    state_ = LoopState::disarmed;
    held_voltage_ = 0.0;
    slewing_ = false;
  }
}

void ControlLoop::remember_pitch(double pitch_rad) noexcept {
  if (!std::isfinite(pitch_rad)) return;
  pitch_history_[history_next_] = pitch_rad;
  history_next_ = (history_next_ + 1) % kPitchHistory;
  history_count_ = std::min(history_count_ + 1, kPitchHistory);
}

double ControlLoop::guard_rate_rad_s() const noexcept {
  if (std::isfinite(meas_.pitch_rate_rad_s)) return meas_.pitch_rate_rad_s;
  if (history_count_ <= rate_window_) return 0.0;
  const std::size_t newest = (history_next_ + kPitchHistory - 1) % kPitchHistory;
  const std::size_t oldest = (newest + kPitchHistory - rate_window_) % kPitchHistory;
  return (pitch_history_[newest] - pitch_history_[oldest]) /
         (static_cast<double>(rate_window_) * config_.base_period_s);
}

double ControlLoop::slew_limited(double target, bool& limited) noexcept {
  limited = false;
  if (!slewing_) return target;
  const double step = config_.switch_slew_v_per_s * config_.base_period_s;
  const double delta = target - applied_voltage_;
  if (std::abs(delta) <= step) {
    slewing_ = false;  // caught up: the new controller's output is applied as it is from now on
    return target;
  }
  limited = true;
  return applied_voltage_ + (delta > 0.0 ? step : -step);
}

void ControlLoop::hold_output(const ctl::ControlOutput& out, Sample& s) noexcept {
  s.update_status = out.status;
  if (out.status == ctl::UpdateStatus::fault || !std::isfinite(out.voltage)) {
    enter_fault(hal::FaultCode::controller_error, "controller returned a fault or a non-finite voltage");
    return;
  }
  if (out.status == ctl::UpdateStatus::fallback) ++fallbacks_;
  held_voltage_ = out.voltage;
}

LoopState ControlLoop::tick(std::uint64_t tick, double reference_rad) noexcept {
  const double now = static_cast<double>(tick) * config_.base_period_s;
  Sample s;
  s.tick = tick;
  s.time_s = now;
  s.reference_rad = reference_rad;

  const auto t0 = TimingClock::now();
  const hal::IoStatus read_status = backend_.read(now, meas_);
  const auto t1 = TimingClock::now();
  s.read_us = micros_since(t0, t1);

  if (state_ != LoopState::faulted) {
    const int requested = fault_request_.exchange(0, std::memory_order_acq_rel);
    if (read_status != hal::IoStatus::ok) {
      enter_fault(backend_.fault().code, backend_.fault().message());
    } else if (requested != 0) {
      enter_fault(static_cast<hal::FaultCode>(requested), "stop requested: safe state");
    } else if (!std::isfinite(meas_.pitch_rad) || std::abs(meas_.pitch_rad) > config_.pitch_limit_rad) {
      char text[96];
      (void)std::snprintf(text, sizeof text, "pitch %.1f deg beyond the soft limit %.1f deg",
                          meas_.pitch_rad * 180.0 / 3.141592653589793,
                          config_.pitch_limit_rad * 180.0 / 3.141592653589793);
      enter_fault(hal::FaultCode::pitch_limit, text);
    }
  }

  remember_pitch(meas_.pitch_rad);
  // The filter follows the beam in every state, so that its rate estimate is ready when the loop arms.
  safety_.observe(meas_.pitch_rad, applied_voltage_);

  ctl::ControlInput in;
  in.time_s = now;
  in.reference_rad = reference_rad;
  in.pitch_rad = meas_.pitch_rad;
  in.pitch_rate_rad_s = meas_.pitch_rate_rad_s;
  in.applied_voltage = applied_voltage_;

  auto t2 = t1;
  if (state_ != LoopState::faulted) {
    apply_requests(in, tick);
    if (state_ == LoopState::armed) {
      // Due on the grid phase_tick_ + k·decimation, or at the first tick after a grid point an overrun
      // skipped: a slow controller never loses an update to a late base tick.
      if (tick >= next_due_tick_) {
        const std::uint64_t n = decimation_[active_];
        next_due_tick_ = tick - (tick - phase_tick_) % n + n;
        const ctl::ControlOutput out = controllers_[active_]->update(in);
        t2 = TimingClock::now();
        s.control_us = micros_since(t1, t2);
        s.controller_ran = true;
        hold_output(out, s);
      } else {
        // Between its updates a controller may deliver an output that arrived asynchronously (external).
        ctl::ControlOutput out;
        if (controllers_[active_]->poll(in, out)) hold_output(out, s);
      }
    }
  }

  double command = 0.0;
  if (state_ == LoopState::armed) {
    command = slew_limited(std::clamp(held_voltage_, -config_.voltage_limit, config_.voltage_limit),
                           s.slew_limited);
    // Between the controller (after the clamp and the slew limit) and the HAL: whatever the controller.
    const SafetyFilter::Result safe = safety_.filter(command, applied_voltage_);
    if (safe.limited) {
      command = safe.voltage;
      s.safety_limited = true;
      ++safety_total_;
      safety_counts_[active_].fetch_add(1, std::memory_order_relaxed);
    }
  }
  const auto t3 = TimingClock::now();
  if (state_ != LoopState::faulted && backend_.write(hal::Command{command}) != hal::IoStatus::ok) {
    enter_fault(backend_.fault().code, backend_.fault().message());
    command = 0.0;
  }
  const auto t4 = TimingClock::now();
  s.write_us = micros_since(t3, t4);
  applied_voltage_ = command;

  // Tracking mode: every controller that did not run in this tick follows the plant and the voltage just
  // commanded (controller.hpp). Cheap by contract (no solve).
  if (state_ != LoopState::faulted) {
    in.command_voltage = command;
    for (std::size_t i = 0; i < controllers_.size(); ++i) {
      if (state_ == LoopState::armed && i == active_) continue;
      controllers_[i]->track(in);
    }
  }

  s.pitch_rad = meas_.pitch_rad;
  s.truth_pitch_rad = meas_.truth_pitch_rad;
  s.pitch_rate_rad_s = meas_.pitch_rate_rad_s;
  s.motor_current_a = meas_.motor_current_a;
  s.voltage = command;
  s.controller_voltage = held_voltage_;
  s.controller_slot = static_cast<std::uint8_t>(active_);
  s.select_refusals = select_refusals_;
  s.safety_interventions = safety_total_;
  s.refused_select_rate_rad_s = refused_rate_rad_s_;
  s.refused_select_braking = refused_braking_;
  s.state = state_;
  s.fault = fault_.code;
  last_ = s;
  return state_;
}

}  // namespace aero2::rt
