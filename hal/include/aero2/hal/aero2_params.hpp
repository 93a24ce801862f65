// The `aero2:` section of a configuration file: the physical bench behind Quanser's HIL API (docs/bench.md).
// Not real-time safe (configure time only).
#pragma once

#include <array>
#include <string>

#include "aero2/config/config_node.hpp"
#include "aero2/hal/aero2_usb_monitor.hpp"

namespace aero2::hal {

// How the controller's u reaches the two motors.
enum class MotorMode : std::uint8_t {
  opposed,      // the paper: u0 = u, u1 = −u (fans in opposition, both push the pitch the same way)
  motor0_only,  // 1-DOF with motor 1 held at 0 V (amplifier 1 stays off): half the torque per volt
};

using LedColour = std::array<double, 3>;  // red, green, blue, each 0..1

// One accelerometer axis of the beam's IMU (other inputs 4000, 4001, 4002 = x, y, z, in m/s²) with its sign.
struct AccelAxis {
  int index = 0;  // 0 = x, 1 = y, 2 = z
  int sign = 1;   // +1 or -1
};

struct Aero2Params {
  // libhil: a bare name is searched by the dynamic loader; a path with '/' is resolved against the folder of
  // the configuration file at parse time.
  std::string library = "libhil.so";
  std::string board_type = "quanser_aero2_usb";  // fixed: the first-generation Aero scales differently
  std::string identifier = "0";                  // first device; "0@tcpip://host:port" reaches a remote one
  int pitch_counts_per_rev = 2880;               // 720 lines × 4 (Aero 2 user manual)
  double watchdog_timeout_s = 0.1;  // hardware watchdog: outputs to the safe state if not reloaded
  int clock_buffer_samples = 2;     // the reader task's buffer (rt.clock: hardware), overwritten on overflow
  double pitch_limit_rad = 0.8727;  // 50°: the backend's own trip, besides the loop's soft limit
  double current_continuous_a = 0.5;  // RMS over current_time_constant_s (first-order filter of i²)
  double current_peak_a = 2.0;        // instantaneous |i|
  double current_time_constant_s = 2.0;
  // The peak trip acts on |i| low-passed with this time constant (first order), so that one noisy sample
  // does not trip and a sustained over-current does (docs/bench.md §5: the bound).
  double current_peak_time_constant_s = 0.01;
  // Encoder vs. rate-channel consistency (catches a stuck or slipping encoder): leaky integral of
  // (rate·dt − Δcounts); tolerance 0 disables the check.
  double rate_check_tolerance_rad = 0.0524;  // 3°
  double rate_check_time_constant_s = 0.5;
  // The rate channel's lag behind the encoder (the board's filter), compensated before the comparison.
  double rate_check_lag_s = 0.0;
  // The level check at configure (every configure: start, `reset`, commissioning): the accelerometer
  // (other 4000..4002) gives the beam's absolute pitch; the encoder is zeroed only when the beam rests
  // within level_max_rad of level. 0 disables the check.
  double level_max_rad = 0.0524;   // 3°
  AccelAxis level_along{0, 1};     // the axis along the beam, positive towards the end that pitch-up lifts
  AccelAxis level_vertical{2, 1};  // the axis perpendicular to the beam, up when the beam is level
  int level_samples = 20;          // readings averaged
  MotorMode motor_mode = MotorMode::opposed;
  bool usb_check = true;
  UsbId usb;
  LedColour led_armed{1.0, 0.5, 0.0};    // configured, watchdog running, amplifiers off
  LedColour led_running{0.0, 1.0, 0.0};  // amplifiers enabled
  LedColour led_fault{1.0, 0.0, 0.0};    // safe state (also the watchdog's expiration state)
};

// Reads `aero2:`. selected = this configuration's backend is aero2: then usb.vid/pid are required when
// usb.check is true. base_period_s is the loop's base tick, for the watchdog-timeout cross-check.
Aero2Params parse_aero2(const config::ConfigNode& node, bool selected, double base_period_s);

}  // namespace aero2::hal
