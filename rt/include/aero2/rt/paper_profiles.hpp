// The named reference profiles aero2d plays (`run_profile`, daemon.start_profile; docs/protocol.md): the
// paper's 80-s run as "paper_80s", its eight step tests back to back as "paper_steps", and each step alone as
// "step_5" ... "step_-40". This function is the one list of their names: every other place asks it.
// Not real-time safe (allocates).
#pragma once

#include <vector>

#include "aero2/rt/reference_profile.hpp"

namespace aero2::rt {

std::vector<ReferenceProfile> paper_profiles();

}  // namespace aero2::rt
