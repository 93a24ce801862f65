// Piecewise-constant reference profiles: the paper's 80-s run and its step tests (Schäfer et al., Sec. II-B;
// docs/evaluation.md). Built before activation; value_at() is real-time safe.
#pragma once

#include <string>
#include <vector>

namespace aero2::rt {

struct ReferenceSegment {
  double duration_s = 0.0;
  double reference_rad = 0.0;
};

class ReferenceProfile {
 public:
  ReferenceProfile() = default;
  ReferenceProfile(std::string name, std::vector<ReferenceSegment> segments);

  // The paper's 80-s run: 0°, 5°, −5°, 20°, −20°, 40°, −40°, 0°, each held 10 s.
  static ReferenceProfile paper_80s();
  // The paper's step test: 10 s at 0°, then 60 s at target.
  static ReferenceProfile step(double target_rad, double before_s = 10.0, double after_s = 60.0);
  static ReferenceProfile constant(double reference_rad, double duration_s);

  // Reference at time t (seconds from the start); the last value holds after the end. Real-time safe.
  double value_at(double t) const noexcept;
  double duration_s() const noexcept { return total_s_; }
  const std::string& name() const { return name_; }
  const std::vector<ReferenceSegment>& segments() const { return segments_; }

 private:
  std::string name_;
  std::vector<ReferenceSegment> segments_;
  std::vector<double> ends_;  // cumulative end time of each segment
  double total_s_ = 0.0;
};

// The eight step targets of the paper, in degrees, in the order of its Table I.
inline const std::vector<double>& paper_step_targets_deg() {
  static const std::vector<double> targets{5.0, 10.0, 20.0, 40.0, -5.0, -10.0, -20.0, -40.0};
  return targets;
}

}  // namespace aero2::rt
