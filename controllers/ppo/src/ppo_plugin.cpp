// The `ppo` plug-in (plugin.hpp): controllers.ppo, a frozen PPO policy (docs/ppo.md, "The controller").
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/plugin.hpp"
#include "aero2/controllers/ppo_controller.hpp"

namespace aero2::ctl {

ControllerPlugin ppo_plugin();

ControllerPlugin ppo_plugin() {
  ControllerPlugin p;
  p.name = "ppo";
  p.description = "PPO policy network, 100 ms; needs controllers.ppo.policy (docs/ppo.md)";
  p.optional_section = true;  // without a policy file there is nothing to run
  p.needs = "controllers.ppo.policy, a policy file";
  p.doc_file = "docs/ppo.md";
  p.doc_heading = "## The controller (`ppo` in YAML)";
  p.schema = {
      {"policy", "file", "— (required)", "safetensors policy, relative to the configuration file (required)",
       true, "../policies/ppo_paper.safetensors"},
      {"period_ms", "number [0.1, 10000]", "the policy's", "must equal the policy's period", true, "100"},
      {"allow_clamping", "boolean", "false", "run a policy whose voltage range exceeds loop.voltage_limit"},
  };
  p.parse = parser<PpoParams>([](const config::ConfigNode& section, const LoopFacts& facts,
                                 const ControllerSections&) { return parse_ppo(section, facts); });
  // A policy file that could not be loaded still counts as configured: building it reports why.
  p.configured =
      query<PpoParams>([](const PpoParams& s) { return s.policy != nullptr || !s.load_error.empty(); });
  p.check_selected = query<PpoParams>([](const PpoParams& s) {
    if (!s.load_error.empty()) throw config::ConfigError(s.load_error);
  });
  p.make = factory<PpoParams>([](const PpoParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
    if (!s.load_error.empty()) throw config::ConfigError(s.load_error);
    return std::make_unique<PpoController>(s);
  });
  p.period_s = query<PpoParams>([](const PpoParams& s) { return s.policy ? s.period_s : 0.0; });
  return p;
}

}  // namespace aero2::ctl
