// The `pid` plug-in (controllers/include/aero2/controllers/plugin.hpp): controllers.pid, the worked example
// of docs/controllers.md "Adding a controller". Its keys: README.md beside this folder's CMakeLists.txt.
#include <memory>

#include "aero2/controllers/plugin.hpp"
#include "pid_controller.hpp"

namespace aero2::ctl {

PidParams parse_pid(const config::ConfigNode& node, const LoopFacts& facts) {
  PidParams p;
  p.model = facts.model;
  p.voltage_limit = facts.voltage_limit;
  p.period_s = node.number_in("period_ms", p.period_s * 1e3, 0.1, 1000.0) * 1e-3;
  p.pole_rad_s = node.number_in("pole_rad_s", p.pole_rad_s, 0.01, 100.0);
  p.rate_filter_s = node.number_in("rate_filter_ms", p.rate_filter_s * 1e3, 0.0, 10000.0) * 1e-3;
  // (s + p)³ against the model: K_d = (3p − damping)/b and K_p = (3p² − gravity)/b must be > 0.
  if (3.0 * p.pole_rad_s <= p.model.damping || 3.0 * p.pole_rad_s * p.pole_rad_s <= p.model.gravity)
    node.fail("pole_rad_s", "too slow for the model: the gains K_p and K_d would not be positive");
  return p;
}

ControllerPlugin pid_plugin();

ControllerPlugin pid_plugin() {
  ControllerPlugin p;
  p.name = "pid";
  p.description = "PID with gravity feed-forward, poles placed on the model (controllers/pid/README.md)";
  p.optional_section = true;  // configured by its section: not one of the paper's set
  p.needs = "a controllers.pid mapping, {} for the defaults";
  p.doc_file = "controllers/pid/README.md";
  p.doc_heading = "## Configuration";
  p.schema = {
      {"period_ms", "number [0.1, 1000]", "10", "update period (a whole multiple of the base tick)"},
      {"pole_rad_s", "number [0.01, 100]", "1.5", "the triple closed-loop pole −p of the linearised loop"},
      {"rate_filter_ms", "number [0, 10000]", "50", "time constant of the filter on the differenced pitch"},
  };
  p.parse = parser<PidParams>([](const config::ConfigNode& section, const LoopFacts& facts,
                                 const ControllerSections&) { return parse_pid(section, facts); });
  p.make = factory<PidParams>([](const PidParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
    return std::make_unique<PidController>(s);
  });
  p.period_s = query<PidParams>([](const PidParams& s) { return s.period_s; });
  return p;
}

}  // namespace aero2::ctl
