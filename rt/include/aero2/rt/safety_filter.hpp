// The braking-envelope safety filter (docs/safety.md): between the controller's voltage and the HAL, on
// every backend, it keeps the beam inside a pitch envelope by changing the voltage only when the beam could
// otherwise no longer be stopped inside the envelope.
//
// Each tick, from the measured pitch and a rate estimate with a proven error bound, it asks of the voltage
// the controller wants: held for the next tick, after the voltage already on the wire for the tick in
// between (the one-tick delay), and with every model error the margins allow acting against it, can full
// opposite voltage from then on still stop the beam before the envelope's edge? If yes, the voltage passes
// unchanged; if not, the filter applies the voltage closest to it that passes (a fixed number of bisection
// steps on a monotonic condition), and full opposite voltage only when no voltage passes.
//
// Everything is allocated in the object (fixed arrays): observe() and filter() are real-time safe and O(1):
// no allocation, locking, logging or syscalls.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

namespace aero2::rt {

struct SafetyConfig {
  bool enabled = true;
  double envelope_min_rad = -58.0 * 0.017453292519943295;  // the beam is kept inside [min, max]
  double envelope_max_rad = 58.0 * 0.017453292519943295;
  // The design model (the top-level `model:`), dθ/dt = ω, dω/dt = −damping·ω − gravity·sin θ + input_gain·u.
  double gravity = 0.8185;
  double damping = 0.0503;
  double input_gain = 0.0682;
  // Model error the guarantee covers: the plant's angular acceleration differs from the model's by at most
  // max(relative·(input_gain·|u| + gravity·|sin θ| + damping·|ω|), absolute). relative = 1/3 covers a beam
  // 25 % heavier than the model whose amplifier delivers 15 % less than commanded (0.85/1.25 = 0.68 of the
  // model's thrust) and one 25 % lighter (1/0.75 = 4/3 of every term); absolute = 0.5 rad/s² an unmodelled
  // constant torque (imbalance) of that size.
  double relative_error = 1.0 / 3.0;
  double absolute_error_rad_s2 = 0.5;
  // Pitch quantum of the encoder (truncating counter: the true pitch is in [measured, measured + quantum)).
  double pitch_quantum_rad = 2.0 * 3.141592653589793 / 2048.0;
  // Span of the rate estimate: the pitch difference over it, corrected by the model's acceleration.
  double rate_window_s = 0.05;
};

class SafetyFilter {
 public:
  static constexpr std::size_t kMaxWindow = 128;

  // voltage_limit: the loop's clamp, the voltage braking can count on (before the delivered-voltage margin).
  // Throws std::invalid_argument for an unusable configuration (not real-time safe).
  SafetyFilter(const SafetyConfig& config, double base_period_s, double voltage_limit);

  // Every tick, armed or not: the measured pitch of this tick and the voltage applied over the tick that
  // just ended (what was written at the previous tick). Real-time safe.
  void observe(double pitch_rad, double applied_voltage) noexcept;

  struct Result {
    double voltage = 0.0;
    bool limited = false;  // the voltage differs from the one asked for
  };
  // The voltage to write this tick for the one wanted (already inside ±voltage_limit); previous: the voltage
  // on the wire until this tick's write takes effect. Real-time safe.
  Result filter(double wanted, double previous) const noexcept;

  // Whether the rate estimate is defined (one window of history after the first observation).
  bool ready() const noexcept { return count_ > window_; }
  double rate_estimate_rad_s() const noexcept { return rate_; }
  double rate_error_bound_rad_s() const noexcept { return rate_error_; }
  const SafetyConfig& config() const noexcept { return config_; }

  // Worst-case decelerating capacity ∫ a_min dθ from `pitch` to `edge` (mirrored coordinates: the beam
  // moves towards +edge, braking at −voltage_limit). Exposed for tests and docs/safety.md's figures.
  double braking_capacity(double pitch, double edge) const noexcept;

 private:
  // Upper bound of the plant's acceleration towards +∞ under voltage u at (pitch, rate) in mirrored
  // coordinates.
  double max_acceleration(double pitch, double rate, double u) const noexcept;
  // Whether voltage u (mirrored) keeps the worst-case state viable for the edge at +edge.
  bool viable(double pitch, double rate, double previous, double u, double edge) const noexcept;
  // The largest mirrored voltage in [−limit, wanted] that is viable (−limit when none is).
  double highest_viable(double pitch, double rate, double previous, double wanted,
                        double edge) const noexcept;
  double model_error(double pitch, double rate, double u) const noexcept;

  SafetyConfig config_;
  double dt_;
  double limit_;
  std::size_t window_;                        // ticks in the rate window
  std::array<double, kMaxWindow> history_{};  // measured pitch per tick
  std::array<double, kMaxWindow> accel_{};    // the model's acceleration over each tick
  std::array<double, kMaxWindow> error_{};    // its error bound over each tick
  std::size_t next_ = 0;
  std::size_t count_ = 0;
  double last_applied_ = 0.0;
  double rate_ = 0.0;
  double rate_error_ = 0.0;
  double pitch_ = 0.0;
};

}  // namespace aero2::rt
