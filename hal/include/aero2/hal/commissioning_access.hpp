// What commissioning (aero2ctl commission, daemon/src/commissioning.cpp) needs from a physical backend
// beyond the loop's read()/write(): each motor on its own, the sensors without a watchdog reload, the
// watchdog's state, and the LED. Implemented by the aero2 backend. Used only while the loop thread is stopped
// (commissioning runs its own, slower loop with its own limits). The calls are real-time safe (HIL I/O into
// fixed buffers) but the commissioning loop does not need them to be.
#pragma once

#include <array>

#include "aero2/hal/backend.hpp"

namespace aero2::hal {

class CommissioningAccess {
 public:
  // Reads pitch, rate channel and currents into out (pitch_counts, pitch_rad, pitch_rate_rad_s,
  // motor_current_a) without reloading the watchdog and without the trip checks. fault on a HIL error.
  virtual IoStatus commission_read(double now_s, Measurement& out) noexcept = 0;
  // Writes u0 to motor 0 and u1 to motor 1 as given (no one_dof_mode mapping), clamped to the amplifier's
  // range. Only with the amplifiers enabled (after activate()); fault otherwise or on a HIL error.
  virtual IoStatus commission_write_motors(double u0, double u1) noexcept = 0;
  // Reloads the hardware watchdog: 1 running, 0 it had expired, < 0 a HIL error.
  virtual int commission_reload_watchdog() noexcept = 0;
  virtual IoStatus commission_write_led(const std::array<double, 3>& rgb) noexcept = 0;
  virtual double commission_watchdog_timeout_s() const noexcept = 0;
  // One accelerometer reading: the beam's pitch from level (deg, the aero2.level axes) and |a| (m/s²).
  // false on a HIL error (a board without the accelerometer channels).
  virtual bool commission_read_level(double& pitch_deg, double& magnitude) noexcept = 0;
  // The level check's limit (aero2.level.max_deg; 0: the check is off).
  virtual double commission_level_max_deg() const noexcept = 0;

 protected:
  ~CommissioningAccess() = default;
};

}  // namespace aero2::hal
