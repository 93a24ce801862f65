#include "aero2/rt/paper_profiles.hpp"

#include <cstdio>
#include <numbers>

namespace aero2::rt {

std::vector<ReferenceProfile> paper_profiles() {
  constexpr double kDeg = std::numbers::pi / 180.0;
  std::vector<ReferenceProfile> profiles;
  profiles.emplace_back("paper_80s", ReferenceProfile::paper_80s().segments());
  std::vector<ReferenceSegment> all_steps;
  for (const double deg : paper_step_targets_deg()) {
    const auto step = ReferenceProfile::step(deg * kDeg);
    all_steps.insert(all_steps.end(), step.segments().begin(), step.segments().end());
  }
  profiles.emplace_back("paper_steps", all_steps);
  for (const double deg : paper_step_targets_deg()) {
    char name[32];
    std::snprintf(name, sizeof name, "step_%g", deg);
    profiles.emplace_back(name, ReferenceProfile::step(deg * kDeg).segments());
  }
  return profiles;
}

}  // namespace aero2::rt
