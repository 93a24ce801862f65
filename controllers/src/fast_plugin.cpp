// The `fast` plug-in (plugin.hpp): controllers.fast, near-time-optimal tracking beyond the paper
// (docs/fast.md; keys: docs/configuration.md).
#include "aero2/controllers/fast_tracking_controller.hpp"
#include "aero2/controllers/plugin.hpp"

namespace aero2::ctl {

ControllerPlugin fast_plugin();

ControllerPlugin fast_plugin() {
  ControllerPlugin p;
  p.name = "fast";
  p.description = "near-time-optimal tracking, beyond the paper (docs/fast.md)";
  p.doc_file = "docs/configuration.md";
  p.doc_heading = "## `controllers.fast`";
  p.schema = {
      {"period_ms", "number [0.1, 100]", "2", "update period (a whole multiple of the base tick)"},
      {"plan_voltage_fraction", "number [0.1, 1]", "0.95", "planned push voltage / loop.voltage_limit"},
      {"brake_voltage_fraction", "number [0.1, 1]", "0.85", "planned braking voltage, likewise"},
      {"Q", "3 numbers, ≥ 0, Q[2] > 0", "[10, 1, 100]", "LQ weights of the tracking feedback"},
      {"R", "number > 0", "0.001", "LQ input weight"},
      {"observer_poles", "3 numbers < 0", "[-4, -5, -6]", "poles of the [θ, ω, d] observer [rad/s]"},
      {"max_plan_s", "number [0.5, 20]", "4", "longest transition a plan may take"},
  };
  p.parse = parser<FastTrackingParams>(
      [](const config::ConfigNode& section, const LoopFacts& facts, const ControllerSections&) {
        return parse_fast_tracking(section, facts);
      });
  p.make = factory<FastTrackingParams>(
      [](const FastTrackingParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
        return std::make_unique<FastTrackingController>(s);
      });
  p.period_s = query<FastTrackingParams>([](const FastTrackingParams& s) { return s.period_s; });
  return p;
}

}  // namespace aero2::ctl
