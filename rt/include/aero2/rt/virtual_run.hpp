// Runs the loop core under the virtual clock: as fast as the CPU allows, tick after tick, with the same
// loop, backend and controller code the daemon runs under the real clock. Not real-time: it allocates the
// sample record up front and is meant for evaluation, CI and training checks. Programs reach it through
// rt::LoopLifecycle::run_virtual (loop_lifecycle.hpp), which owns the loop and the backend's transitions.
#pragma once

#include <cstdint>
#include <optional>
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

struct VirtualRunOptions {
  // Ticks 0 .. ticks−1 run; default: the profile's duration, tick 0 .. round(duration/period).
  std::optional<std::uint64_t> ticks;
  // The loop is disarmed (0 V) from this tick on: the end of an experiment that is followed by a tail.
  std::optional<std::uint64_t> disarm_tick;
};

// Arms the loop at tick 0 and runs the whole profile. The backend must be configured and activated.
VirtualRunResult run_virtual(ControlLoop& loop, const ReferenceProfile& profile,
                             const VirtualRunOptions& options = {});

}  // namespace aero2::rt
