// The `identify` plug-in (plugin.hpp): the identification experiment, whose section is the top-level
// `identification:` (docs/configuration.md, docs/daemon.md "The identification experiment"). An experiment,
// not a tracking controller: aero2d's `identify` command starts it.
#include "aero2/controllers/excitation_plan.hpp"
#include "aero2/controllers/identification_controller.hpp"
#include "aero2/controllers/plugin.hpp"

namespace aero2::ctl {

ControllerPlugin identify_plugin();

ControllerPlugin identify_plugin() {
  ControllerPlugin p;
  p.name = "identify";
  p.description = "the identification experiment: plays an identification.plans entry (docs/daemon.md)";
  p.section = "identification";
  p.experiment = true;
  p.doc_file = "docs/configuration.md";
  p.doc_heading = "## `identification`";
  // NAME: a plan's name. The keys of one plan depend on its kind (steps, prbs, chirp).
  p.schema = {
      {"plan", "a plan's name", "paper", "the plan played without --plan"},
      {"plans.NAME.kind", "steps | prbs | chirp", "steps", "the excitation's kind"},
      {"plans.NAME.closed_loop", "boolean", "false",
       "add the excitation to LQI's output around set_point_deg"},
      {"plans.NAME.set_point_deg", "number", "0", "LQI's reference during the plan"},
      {"plans.NAME.settle_s", "number [0, 60]", "0", "LQI alone (closed loop) or 0 V (open loop) first"},
      {"plans.NAME.levels_v", "numbers", "the paper's", "steps: the voltage levels, in order", true},
      {"plans.NAME.level_s", "number > 0", "8", "steps: how long each level is held"},
      {"plans.NAME.durations_s", "numbers > 0", "8", "steps: one duration per level (not with level_s)",
       true},
      {"plans.NAME.amplitude_v", "number (0, loop.voltage_limit]", "required", "prbs, chirp: the amplitude",
       true},
      {"plans.NAME.duration_s", "number > 0", "required", "prbs, chirp: the excitation's length", true},
      {"plans.NAME.bit_ms", "number", "required", "prbs: how long each bit is held", true},
      {"plans.NAME.order", "integer [2, 16]", "9", "prbs: the shift register's length"},
      {"plans.NAME.f0_hz", "number", "0", "chirp: the sweep's start frequency"},
      {"plans.NAME.f1_hz", "number", "0", "chirp: the sweep's end frequency"},
  };
  p.parse = parser<IdentifySettings>(
      [](const config::ConfigNode& section, const LoopFacts& facts, const ControllerSections& parsed) {
        return IdentifySettings{parse_identification(section, facts), parsed.get<LqiParams>("lqi")};
      });
  p.make = factory<IdentifySettings>(
      [](const IdentifySettings& s, const LoopFacts& facts) -> std::unique_ptr<Controller> {
        return std::make_unique<IdentificationController>(s.plans, s.lqi, facts.base_period_s);
      });
  return p;
}

}  // namespace aero2::ctl
