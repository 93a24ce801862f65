// Runs the loop core under the virtual clock: as fast as the CPU allows, tick after tick, with the same
// loop, backend and controller code the daemon runs under the real clock. Not real-time: it allocates the
// sample record up front and is meant for evaluation, CI and training checks.
#pragma once

#include <cstdint>
#include <vector>

#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/reference_profile.hpp"

namespace aero2::rt {

struct VirtualRunResult {
  std::vector<Sample> samples;  // one per base tick, tick 0 .. duration/period
  bool faulted = false;
  hal::Fault fault;
  std::uint64_t fallbacks = 0;
};

// Arms the loop at tick 0 and runs the whole profile. The backend must be configured and activated.
VirtualRunResult run_virtual(ControlLoop& loop, const ReferenceProfile& profile);

}  // namespace aero2::rt
