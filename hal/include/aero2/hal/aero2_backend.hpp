// The physical bench: a Quanser Aero 2 on USB, driven through Quanser's HIL C API (libhil, loaded at run
// time) with a libusb presence check and hot-unplug stop. Channel map and scaling: docs/bench.md (from the
// Aero 2 user manual and Quanser's Python pal/products/aero2.py) and hil_api.hpp.
//
// Safe sequencing, on every path:
//   configure()  load libhil, check the USB device, open the board, clear a watchdog left expired by a run
//                that was killed, 0 V, amplifiers off, zero the encoders, LED "armed", watchdog expiration
//                states (0 V, amplifiers off, LED "fault")                    (not real-time safe; throws)
//   activate()   0 V; the amplifiers are enabled by the first write()        (not real-time safe; throws)
//   read()       first call: start the hardware watchdog (so nothing between configure and the loop's first
//                tick can trip it); then one hil_read (pitch, currents, rate) or the sample the board's
//                reader task delivered (SampleClock); reload the watchdog every timeout/4; trip checks
//                                                                              (real-time safe)
//   write()      one hil_write: u0 = u, u1 = −u (or 0 V in motor0_only mode); the first one after activate()
//                also enables the amplifiers and sets the LED "running"      (real-time safe)
//   any trip, deactivate(), cleanup(), the destructor, exit() and std::terminate:
//                0 V, amplifiers off, LED "fault", reader task stopped, watchdog stop and clear (then close,
//                outside the RT path)
//
// Trips (each ends in the safe state inside the tick that saw it, with the cause in fault()): any HIL error
// (Quanser's text and the failing call), a watchdog that had expired, pitch beyond aero2.pitch_limit_deg,
// motor current beyond the peak or the continuous (RMS) limit, encoder/rate-channel disagreement, USB unplug.
#pragma once

#include <array>
#include <atomic>
#include <memory>

#include "aero2/hal/aero2_hil_library.hpp"
#include "aero2/hal/aero2_params.hpp"
#include "aero2/hal/aero2_usb_monitor.hpp"
#include "aero2/hal/backend.hpp"
#include "aero2/hal/commissioning_access.hpp"
#include "aero2/hal/sample_clock.hpp"

namespace aero2::hal {

class Aero2Backend final : public Backend, public SampleClock, public CommissioningAccess {
 public:
  enum class State : std::uint8_t {
    closed,      // no board open
    configured,  // open, 0 V, amplifiers off (the watchdog starts at the first read)
    active,      // activated: the amplifiers are on from the first write on
    safe,        // after a trip or deactivate(): 0 V, amplifiers off, watchdog stopped; board still open
  };

  explicit Aero2Backend(const Aero2Params& params);
  ~Aero2Backend() override;

  std::string_view name() const noexcept override { return "aero2"; }
  void configure() override;
  void activate() override;
  IoStatus read(double now_s, Measurement& out) noexcept override;
  IoStatus write(const Command& command) noexcept override;
  void deactivate() noexcept override;
  void cleanup() noexcept override;
  const Fault& fault() const noexcept override { return fault_; }
  int pitch_counts_per_rev() const noexcept override { return params_.pitch_counts_per_rev; }

  // SampleClock (`rt.clock: hardware`): the board's reader task on HARDWARE_CLOCK_0 at the loop rate,
  // aero2.clock_buffer_samples deep, BUFFER_MODE_OVERWRITE_ON_OVERFLOW.
  void prepare_sample_clock(double period_s) override;
  std::uint64_t wait_sample() noexcept override;

  // The hot-unplug signal: the USB monitor's event thread calls it (tests call it in place of a real unplug).
  // Lock-free, callable from any thread; the next read() trips with device_lost.
  void notify_device_lost() noexcept { device_lost_.store(true, std::memory_order_release); }

  State state() const noexcept { return state_; }
  bool amplifiers_enabled() const noexcept { return state_ == State::active && amplifiers_on_; }
  bool watchdog_running() const noexcept { return watchdog_running_; }
  const Aero2Params& params() const noexcept { return params_; }
  // What the last configure() went on after (empty: nothing): the LED's refused expiration state.
  const char* setup_warning() const noexcept { return setup_warning_; }
  // The beam's tilt from level the accelerometer gave at the last configure (kNotAvailable: not checked).
  double level_rad() const noexcept { return level_rad_; }
  // hil_write was refused: the backend writes one channel kind per call.
  bool separate_writes() const noexcept { return separate_writes_; }

  // Brings every configured Aero2Backend of this process to the safe state and closes its board. Registered
  // with atexit() and std::set_terminate() at the first configure(); best effort (not real-time safe).
  static void emergency_stop_all() noexcept;

 private:
  IoStatus trip(FaultCode code, const char* format, ...) noexcept __attribute__((format(printf, 3, 4)));
  IoStatus trip_hil(const char* call, hil::t_error rc) noexcept;
  IoStatus trip_refused(const char* call, hil::t_error rc) noexcept;
  [[noreturn]] void fail_setup(const char* call, hil::t_error rc, const char* hint);
  void safe_stop() noexcept;
  void close_board() noexcept;
  hil::t_error write_leds(const LedColour& colour) noexcept;
  hil::t_error write_voltages(double u0, double u1) noexcept;
  hil::t_error write_amplifiers(bool enable0, bool enable1) noexcept;
  // The tick's voltage write: one hil_write, or hil_write_analog where the board refuses hil_write.
  hil::t_error write_tick_voltages(const double (&v)[2]) noexcept;
  // The accelerometer averaged over level_samples readings: the beam's pitch from level and |a|.
  bool read_level(double& pitch_rad, double& magnitude, hil::t_error& rc, int samples) noexcept;
  // At configure, before the encoders are zeroed: throws (board closed) when the beam is off level.
  void check_level();
  hil::t_error read_inputs(hil::t_int32& counts, double (&currents)[2], double& rate_counts_s) noexcept;
  void stop_task() noexcept;
  void delete_task() noexcept;

  Aero2Params params_;
  std::unique_ptr<HilLibrary> lib_;
  std::unique_ptr<UsbDeviceMonitor> usb_;
  hil::t_card card_ = nullptr;
  State state_ = State::closed;
  Fault fault_;
  std::atomic<bool> device_lost_{false};
  bool watchdog_expired_ = false;
  bool watchdog_running_ = false;
  bool amplifiers_on_ = false;
  double last_reload_s_ = 0.0;

  // The board's reader task (SampleClock), and the sample wait_sample() got for the next read().
  hil::t_task task_ = nullptr;
  double task_frequency_hz_ = 0.0;
  bool task_started_ = false;
  bool sample_ready_ = false;
  const char* sample_failed_call_ = nullptr;  // a failed task call, reported by the next read()
  hil::t_error sample_failed_rc_ = 0;
  hil::t_int overflows_ = 0;
  double sample_analog_[2] = {0.0, 0.0};
  hil::t_int32 sample_counts_ = 0;
  double sample_rate_ = 0.0;
  char usb_text_[16] = {};

  // Per-tick state of the trip checks (reset at configure).
  bool have_last_ = false;
  double last_time_s_ = 0.0;
  hil::t_int32 last_counts_ = 0;
  double last_rate_counts_s_ = 0.0;
  double rate_residual_counts_ = 0.0;
  std::array<double, 2> current_sq_filtered_{};
  std::array<double, 2> current_abs_filtered_{};
  bool separate_writes_ = false;  // the board refused hil_write: one call per channel kind
  char setup_warning_[512] = {};  // a refusal configure() went on after (the LED's expiration state)
  double level_rad_ = kNotAvailable;
  double level_along_ = 0.0, level_vertical_ = 0.0;

 public:
  // Commissioning (hal/commissioning_access.hpp): each motor alone, sensors without a reload, the watchdog's
  // state, the LED. Only while the loop thread is stopped.
  IoStatus commission_read(double now_s, Measurement& out) noexcept override;
  IoStatus commission_write_motors(double u0, double u1) noexcept override;
  int commission_reload_watchdog() noexcept override;
  IoStatus commission_write_led(const std::array<double, 3>& rgb) noexcept override;
  double commission_watchdog_timeout_s() const noexcept override { return params_.watchdog_timeout_s; }
  bool commission_read_level(double& pitch_deg, double& magnitude) noexcept override;
  double commission_level_max_deg() const noexcept override;
};

}  // namespace aero2::hal
