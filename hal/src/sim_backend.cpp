#include "aero2/hal/sim_backend.hpp"

#include <cmath>

namespace aero2::hal {

SimBackend::SimBackend(const SimBackendParams& params) : params_(params), plant_(params.plant) {}

void SimBackend::configure() {
  plant_.reset(params_.initial, 0.0);
  held_voltage_ = 0.0;
  last_time_s_ = 0.0;
  fault_.clear();
  configured_ = true;
  enabled_ = false;
}

void SimBackend::activate() {
  if (!configured_) throw Error("sim: activate() before configure()");
  enabled_ = true;
}

IoStatus SimBackend::read(double now_s, Measurement& out) noexcept {
  if (now_s > last_time_s_) {
    plant_.advance(enabled_ ? held_voltage_ : 0.0, now_s - last_time_s_);
    last_time_s_ = now_s;
  }
  out.time_s = now_s;
  out.pitch_counts = plant_.encoder_counts();
  out.pitch_rad = plant_.counts_to_rad(out.pitch_counts);
  out.pitch_rate_rad_s = kNotAvailable;  // the bench has no rate sensor on the 1-DOF path the paper uses
  out.truth_pitch_rad = plant_.state().pitch_rad;
  out.motor_current_a = {kNotAvailable, kNotAvailable};
  return IoStatus::ok;
}

IoStatus SimBackend::write(const Command& command) noexcept {
  if (!std::isfinite(command.voltage)) {
    held_voltage_ = 0.0;
    fault_.set(FaultCode::invalid_command, "sim: non-finite voltage command");
    return IoStatus::fault;
  }
  held_voltage_ = command.voltage;
  return IoStatus::ok;
}

void SimBackend::deactivate() noexcept {
  held_voltage_ = 0.0;
  enabled_ = false;
}

void SimBackend::cleanup() noexcept {
  deactivate();
  configured_ = false;
}

}  // namespace aero2::hal
