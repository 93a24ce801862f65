#include "aero2/rt/reference_profile.hpp"

#include <algorithm>
#include <numbers>
#include <stdexcept>

namespace aero2::rt {

ReferenceProfile::ReferenceProfile(std::string name, std::vector<ReferenceSegment> segments)
    : name_(std::move(name)), segments_(std::move(segments)) {
  if (segments_.empty()) throw std::invalid_argument("reference profile '" + name_ + "' has no segments");
  for (const auto& s : segments_) {
    if (!(s.duration_s > 0.0))
      throw std::invalid_argument("reference profile segment with non-positive duration");
    total_s_ += s.duration_s;
    ends_.push_back(total_s_);
  }
}

ReferenceProfile ReferenceProfile::paper_80s() {
  constexpr double kDeg = std::numbers::pi / 180.0;
  std::vector<ReferenceSegment> segs;
  for (double deg : {0.0, 5.0, -5.0, 20.0, -20.0, 40.0, -40.0, 0.0}) segs.push_back({10.0, deg * kDeg});
  return ReferenceProfile("profile80", std::move(segs));
}

ReferenceProfile ReferenceProfile::step(double target_rad, double before_s, double after_s) {
  return ReferenceProfile("step", {{before_s, 0.0}, {after_s, target_rad}});
}

ReferenceProfile ReferenceProfile::constant(double reference_rad, double duration_s) {
  return ReferenceProfile("constant", {{duration_s, reference_rad}});
}

double ReferenceProfile::value_at(double t) const noexcept {
  if (segments_.empty()) return 0.0;
  // Segments are few (≤ a dozen): a linear scan is cheaper than a binary search and allocation-free.
  for (std::size_t i = 0; i < ends_.size(); ++i) {
    if (t < ends_[i]) return segments_[i].reference_rad;
  }
  return segments_.back().reference_rad;
}

}  // namespace aero2::rt
