#include "aero2/rt/virtual_run.hpp"

#include <cmath>

namespace aero2::rt {

VirtualRunResult run_virtual(ControlLoop& loop, const ReferenceProfile& profile,
                             const VirtualRunOptions& options) {
  VirtualRunResult result;
  const double period = loop.config().base_period_s;
  const std::uint64_t ticks =
      options.ticks ? *options.ticks
                    : static_cast<std::uint64_t>(std::llround(profile.duration_s() / period)) + 1;
  result.samples.reserve(ticks);
  loop.request_arm(true);
  for (std::uint64_t k = 0; k < ticks; ++k) {
    if (options.disarm_tick && k == *options.disarm_tick) loop.request_arm(false);
    const double t = static_cast<double>(k) * period;
    const LoopState state = loop.tick(k, profile.value_at(t));
    result.samples.push_back(loop.last());
    if (state == LoopState::faulted) {
      result.faulted = true;
      result.fault = loop.fault();
      break;
    }
  }
  result.fallbacks = loop.fallback_count();
  return result;
}

}  // namespace aero2::rt
