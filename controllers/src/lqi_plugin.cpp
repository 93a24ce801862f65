// The `lqi` plug-in (plugin.hpp): controllers.lqi, the paper's LQI (docs/lqi.md; keys:
// docs/configuration.md).
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/controllers/plugin.hpp"

namespace aero2::ctl {

ControllerPlugin lqi_plugin();

ControllerPlugin lqi_plugin() {
  ControllerPlugin p;
  p.name = "lqi";
  p.description = "LQI state feedback with integral action, 2 ms (docs/lqi.md)";
  p.doc_file = "docs/configuration.md";
  p.doc_heading = "## `controllers.lqi`";
  p.schema = {
      {"period_ms", "number [0.1, 1000]", "2", "update period"},
      {"Q", "3 numbers", "[10, 1, 100]", "diagonal of Q for [θ, ω, x_i]; all ≥ 0, Q[2] > 0"},
      {"R", "number > 0", "0.001", "> 0"},
      {"rate_estimator", "observer | filtered_derivative", "observer", "observer | filtered_derivative"},
      {"observer_poles", "3 numbers < 0", "[-4, -5, -6]", "poles of the [θ, ω, d] observer [rad/s]"},
      {"derivative_cutoff_hz", "number", "3", "cut-off of the filtered derivative"},
  };
  p.parse = parser<LqiParams>([](const config::ConfigNode& section, const LoopFacts& facts,
                                 const ControllerSections&) { return parse_lqi(section, facts); });
  p.make = factory<LqiParams>([](const LqiParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
    return std::make_unique<LqiController>(s);
  });
  p.period_s = query<LqiParams>([](const LqiParams& s) { return s.period_s; });
  return p;
}

}  // namespace aero2::ctl
