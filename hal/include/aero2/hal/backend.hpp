// The hardware abstraction layer: one interface, many backends (sim, aero2 over Quanser HIL, can).
//
// Lifecycle, after ros2_control's hardware_interface:
//
//   configure()  talk to the device, allocate everything, command 0 V      (not real-time safe; may throw)
//   activate()   enable the amplifiers                                     (not real-time safe; may throw)
//   read()/write() once per base tick                                      (real-time safe, noexcept)
//   deactivate() 0 V, amplifiers off; idempotent, callable at any time     (noexcept)
//   cleanup()    release the device                                        (noexcept)
//
// Set-up failures throw hal::Error with the cause. In the loop, errors are status values: read()/write()
// return IoStatus::fault and fault() says why in a preallocated buffer, so the RT thread never allocates.
#pragma once

#include <array>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string_view>

namespace aero2::hal {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

inline constexpr double kNotAvailable = std::numeric_limits<double>::quiet_NaN();

// What the loop gets each tick. Optional channels are NaN when the backend has none.
struct Measurement {
  double time_s = 0.0;                      // loop time the measurement belongs to
  std::int32_t pitch_counts = 0;            // raw encoder counts (zeroed at configure)
  double pitch_rad = 0.0;                   // counts scaled by the backend's counts per revolution
  double pitch_rate_rad_s = kNotAvailable;  // a rate channel where the hardware has one
  double truth_pitch_rad = kNotAvailable;   // simulated plants only: the exact pitch, for evaluation
  std::array<double, 2> motor_current_a{kNotAvailable, kNotAvailable};
};

// The command: u in volts, applied as u0 = u on motor 0 and u1 = -u on motor 1 (fans in opposition).
struct Command {
  double voltage = 0.0;
};

enum class IoStatus : std::uint8_t { ok, fault };

enum class FaultCode : std::uint8_t {
  none,
  device_error,      // the device or its library reported an error
  device_lost,       // unplugged, or the remote plant stopped answering
  watchdog_expired,  // the hardware watchdog had expired
  over_current,
  pitch_limit,
  invalid_command,
  controller_error,
  requested,  // an operator's stop that must still end in the safe state
};

const char* to_string(FaultCode code) noexcept;

// A fault with its cause, stored without allocation.
struct Fault {
  FaultCode code = FaultCode::none;
  std::array<char, 192> text{};

  bool active() const noexcept { return code != FaultCode::none; }
  const char* message() const noexcept { return text.data(); }
  // printf-style; truncates. Real-time safe (vsnprintf into the fixed buffer, no allocation).
  void set(FaultCode c, const char* format, ...) noexcept __attribute__((format(printf, 3, 4)));
  void clear() noexcept {
    code = FaultCode::none;
    text[0] = '\0';
  }
};

class Backend {
 public:
  virtual ~Backend() = default;
  Backend() = default;
  Backend(const Backend&) = delete;
  Backend& operator=(const Backend&) = delete;

  virtual std::string_view name() const noexcept = 0;
  // True when the backend moves real hardware (aero2, can): such a backend starts disarmed, latches faults
  // and refuses switches that are not bumpless unless forced. A simulated plant returns false.
  virtual bool physical() const noexcept { return true; }

  virtual void configure() = 0;
  virtual void activate() = 0;

  // Reads the plant at loop time now_s (seconds since the loop started). A simulated plant advances to now_s
  // holding the last command; a physical backend reads its channels. Real-time safe.
  virtual IoStatus read(double now_s, Measurement& out) noexcept = 0;
  // Writes the command (already clamped by the loop's safety layer). Real-time safe.
  virtual IoStatus write(const Command& command) noexcept = 0;

  virtual void deactivate() noexcept = 0;
  virtual void cleanup() noexcept = 0;

  // Why the last read()/write() returned fault. Valid until the next configure().
  virtual const Fault& fault() const noexcept = 0;
  // Counts per revolution of the pitch encoder, so the loop and telemetry can report resolution.
  virtual int pitch_counts_per_rev() const noexcept = 0;
};

}  // namespace aero2::hal
