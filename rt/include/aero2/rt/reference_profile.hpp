// Reference profiles: the paper's 80-s run and its step tests (Schäfer et al., Sec. II-B), and continuous
// references made of segments (hold, ramp, sine, chirp) or sampled from a file (docs/evaluation.md,
// "Reference profiles from files"). Built before activation; value_at(), rate_at() and sample() are real-time
// safe (no allocation, O(log n) in the number of segments).
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace aero2::rt {

enum class SegmentKind : std::uint8_t {
  hold,               // r = value
  ramp,               // r = value + (end − value)·τ/T: a straight line from value to end
  sine,               // r = value + amplitude·sin(2π f0 τ + phase)
  chirp_linear,       // r = value + amplitude·sin(φ(τ) + phase), frequency f0 → f1 linearly in τ
  chirp_exponential,  // the same, frequency f0·(f1/f0)^(τ/T)
};
const char* to_string(SegmentKind kind) noexcept;

// One segment; τ is the time since the segment's start, T its duration. {duration, value} is a hold (the
// paper's profiles are lists of holds). The named constructors below make the others.
struct ReferenceSegment {
  double duration_s = 0.0;
  double reference_rad = 0.0;  // hold: the value; ramp: the start; sine, chirp: the offset
  SegmentKind kind = SegmentKind::hold;
  double end_rad = 0.0;        // ramp: the value at τ = T
  double amplitude_rad = 0.0;  // sine, chirp
  double f0_hz = 0.0;          // sine: the frequency; chirp: the frequency at τ = 0
  double f1_hz = 0.0;          // chirp: the frequency at τ = T
  double phase_rad = 0.0;      // sine, chirp

  static ReferenceSegment hold(double duration_s, double value_rad);
  static ReferenceSegment ramp(double duration_s, double from_rad, double to_rad);
  static ReferenceSegment sine(double duration_s, double offset_rad, double amplitude_rad,
                               double frequency_hz, double phase_rad = 0.0);
  // exponential: the frequency sweeps geometrically (equal time per octave); else linearly.
  static ReferenceSegment chirp(double duration_s, double offset_rad, double amplitude_rad, double f0_hz,
                                double f1_hz, bool exponential = false, double phase_rad = 0.0);

  // The value and its time derivative at τ (clamped to [0, T]). Real-time safe.
  double value(double tau) const noexcept;
  double rate(double tau) const noexcept;
  double end_value() const noexcept { return value(duration_s); }
};

// A change of set point in a piecewise-constant profile (what the step-limit tools need).
struct SetPointChange {
  double time_s = 0.0;  // when the new value starts
  double from_rad = 0.0;
  double to_rad = 0.0;
  double hold_s = 0.0;  // how long the new value holds: to the next change, or to the profile's end
};

class ReferenceProfile {
 public:
  // Segments a profile holds (a 2-ms CSV of 600 s); a profile file lasts at most kMaxDurationS (loader).
  static constexpr double kMaxDurationS = 600.0;
  static constexpr std::size_t kMaxSegments = 300'000;

  ReferenceProfile() = default;
  // Throws std::invalid_argument: no segments, more than kMaxSegments, a duration that is not > 0, a
  // non-finite parameter, a chirp frequency that is not > 0. (Built in code, a profile may last any time.)
  ReferenceProfile(std::string name, std::vector<ReferenceSegment> segments);

  // The paper's 80-s run: 0°, 5°, −5°, 20°, −20°, 40°, −40°, 0°, each held 10 s.
  static ReferenceProfile paper_80s();
  // The paper's step test: 10 s at 0°, then 60 s at target.
  static ReferenceProfile step(double target_rad, double before_s = 10.0, double after_s = 60.0);
  static ReferenceProfile constant(double reference_rad, double duration_s);

  // Reference at time t (seconds from the start); before 0 the first segment's start, after the end the last
  // segment's end value. Real-time safe, O(log n).
  double value_at(double t) const noexcept;
  // dr/dt at t (0 outside the profile; a hold's jump is not a rate). Real-time safe.
  double rate_at(double t) const noexcept;
  // out[i] = value_at(t0 + i·dt): a preview horizon. Real-time safe.
  void sample(double t0, double dt, std::span<double> out) const noexcept;

  double duration_s() const noexcept { return total_s_; }
  const std::string& name() const { return name_; }
  const std::vector<ReferenceSegment>& segments() const { return segments_; }
  // When segment i starts (the sum of the durations before it).
  double segment_start_s(std::size_t i) const noexcept { return i == 0 ? 0.0 : ends_[i - 1]; }
  // Every segment a hold: the profile is a sequence of steps.
  bool piecewise_constant() const noexcept { return piecewise_constant_; }
  // The set-point changes of a piecewise-constant profile, in time order; adjacent holds of equal value are
  // one. Throws std::logic_error when the profile is not piecewise constant. Not real-time safe.
  std::vector<SetPointChange> set_point_changes() const;

 private:
  std::size_t index_at(double t) const noexcept;

  std::string name_;
  std::vector<ReferenceSegment> segments_;
  std::vector<double> ends_;  // cumulative end time of each segment
  double total_s_ = 0.0;
  bool piecewise_constant_ = true;
};

// The eight step targets of the paper, in degrees, in the order of its Table I.
inline const std::vector<double>& paper_step_targets_deg() {
  static const std::vector<double> targets{5.0, 10.0, 20.0, 40.0, -5.0, -10.0, -20.0, -40.0};
  return targets;
}

}  // namespace aero2::rt
