// The loop's facts every controller is designed against, in one struct: the identified model, the base tick,
// the safety clamp on the voltage and the soft pitch limit (and the loop thread's priority, which a
// controller's own threads must stay below). The configuration fills it once (SystemConfig from `model:`,
// `loop:` and `rt:`); every controller's parser and factory receive it (plugin.hpp), so that no controller
// section restates a loop default.
//
// Plain data; whole_ticks() is real-time safe (arithmetic only).
#pragma once

#include <cmath>
#include <cstdint>

#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

struct LoopFacts {
  sim::PitchModel model;  // the identified model the controllers are designed on
  double base_period_s = 0.002;
  double voltage_limit = 24.0;      // safety clamp on |u| [V] (≤ the amplifier's limit)
  double pitch_limit_rad = 1.0472;  // |θ| beyond it: 0 V and a fault (the soft limit, 60° to 5 digits)
  int rt_priority = 0;  // the loop thread's SCHED_FIFO priority (rt.priority; 0 where no daemon runs)
};

// How many base ticks a controller period spans, when it is a whole multiple of the base period (the loop
// runs a controller every N-th tick); 0 when it is not. The one place the rule is written: the loop refuses
// such a controller (rt::ControlLoop), the configuration names the file, line and key first.
inline std::uint64_t whole_ticks(double period_s, double base_period_s) noexcept {
  if (!(period_s > 0.0) || !(base_period_s > 0.0)) return 0;
  const double ratio = period_s / base_period_s;
  const double n = std::round(ratio);
  if (!(n >= 1.0) || std::abs(ratio - n) > 1e-6 * ratio) return 0;
  return static_cast<std::uint64_t>(n);
}

}  // namespace aero2::ctl
