#include "aero2/controllers/identification_controller.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace aero2::ctl {

namespace {

LqiParams at_period(LqiParams p, double period_s) {
  p.period_s = period_s;  // the inner LQI runs at every base tick, with the identify controller
  return p;
}

}  // namespace

IdentificationController::IdentificationController(const IdentificationParams& params, const LqiParams& lqi,
                                                   double base_period_s)
    : lqi_(at_period(lqi, base_period_s)), period_s_(base_period_s) {
  plans_.reserve(params.plans.size());
  for (const auto& spec : params.plans) plans_.emplace_back(spec, base_period_s);
  if (const auto i = params.find(params.default_plan)) chosen_.store(static_cast<int>(*i));
}

void IdentificationController::choose_plan(std::size_t index) {
  if (index >= plans_.size()) throw std::out_of_range("identify: no plan " + std::to_string(index));
  chosen_.store(static_cast<int>(index), std::memory_order_release);
}

IdentificationController::Progress IdentificationController::progress() const noexcept {
  Progress p;
  p.plan = started_plan_.load(std::memory_order_acquire);
  p.start_tick = start_tick_.load(std::memory_order_acquire);
  p.played = played_.load(std::memory_order_acquire);
  p.finished = finished_.load(std::memory_order_acquire);
  return p;
}

void IdentificationController::reset(const ControlInput& input) noexcept {
  const int chosen = chosen_.load(std::memory_order_acquire);
  running_ = plans_.empty() ? nullptr : &plans_[static_cast<std::size_t>(chosen)];
  start_time_s_ = input.time_s;
  last_excitation_v_ = 0.0;
  played_.store(0, std::memory_order_relaxed);
  finished_.store(running_ == nullptr, std::memory_order_relaxed);
  start_tick_.store(static_cast<std::uint64_t>(std::llround(input.time_s / period_s_)),
                    std::memory_order_relaxed);
  started_plan_.store(running_ ? chosen : -1, std::memory_order_release);
  if (running_ != nullptr && running_->spec().closed_loop) {
    ControlInput in = input;
    in.reference_rad = running_->spec().set_point_rad;
    lqi_.reset(in);
  }
}

ControlOutput IdentificationController::update(const ControlInput& input) noexcept {
  if (running_ == nullptr) return {0.0, UpdateStatus::ok};
  // The plan's tick from loop time: a base period the real-time runner skipped is still plan time.
  const double elapsed = (input.time_s - start_time_s_) / period_s_;
  const auto k = static_cast<std::uint64_t>(std::max(0.0, std::round(elapsed)));
  if (k >= running_->ticks()) {
    played_.store(running_->ticks(), std::memory_order_relaxed);
    finished_.store(true, std::memory_order_release);
    last_excitation_v_ = 0.0;
    return {0.0, UpdateStatus::ok};  // the safe hold until aero2d disarms: 0 V, as `disarm` holds
  }
  const double excitation = running_->voltage(k);
  played_.store(k + 1, std::memory_order_release);
  if (!running_->spec().closed_loop) return {excitation, UpdateStatus::ok};
  ControlInput in = input;
  in.reference_rad = running_->spec().set_point_rad;
  in.applied_voltage = input.applied_voltage - last_excitation_v_;
  const ControlOutput lqi = lqi_.update(in);
  last_excitation_v_ = excitation;
  return {lqi.voltage + excitation, lqi.status};
}

void IdentificationController::track(const ControlInput& input) noexcept {
  lqi_.track(input);
}

}  // namespace aero2::ctl
