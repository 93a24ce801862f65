// The `preview` plug-in (controllers/include/aero2/controllers/plugin.hpp): controllers.preview, the tracker
// that plans a known reference's preview-optimal trajectory (docs/preview.md). Its feedback, fallback and
// period are controllers.fast's (parsed before it: it comes after fast in the registration order).
#include <cmath>
#include <memory>
#include <numbers>
#include <stdexcept>

#include "aero2/controllers/plugin.hpp"
#include "aero2/controllers/preview_tracking_controller.hpp"

namespace aero2::ctl {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

PreviewTrackingParams parse_preview(const config::ConfigNode& node, const LoopFacts& facts,
                                    const ControllerSections& parsed) {
  PreviewTrackingParams p;
  (void)facts;  // the loop's facts reach it through controllers.fast's settings
  const auto* fast = parsed.find<FastTrackingParams>("fast");
  if (fast == nullptr) throw std::logic_error("controllers.preview: fast must be registered before it");
  p.fast = *fast;
  p.voltage_fraction = node.number_in("voltage_fraction", p.voltage_fraction, 0.1, 1.0);
  p.plan_step_s = node.number_in("plan_step_ms", p.plan_step_s * 1e3, 1.0, 100.0) * 1e-3;
  p.reference_tolerance_rad =
      node.number_in("reference_tolerance_deg", p.reference_tolerance_rad / kDeg, 0.0, 10.0) * kDeg;
  p.disturbance_feedforward = node.boolean("disturbance_feedforward", p.disturbance_feedforward);
  return p;
}

}  // namespace

ControllerPlugin preview_plugin();

ControllerPlugin preview_plugin() {
  ControllerPlugin p;
  p.name = "preview";
  p.description =
      "plans the preview-optimal trajectory of a known reference and follows it; `fast` otherwise "
      "(docs/preview.md)";
  p.doc_file = "docs/preview.md";
  p.doc_heading = "## Configuration";
  p.schema = {
      {"voltage_fraction", "number [0.1, 1]", "0.93", "the plan's |u| bound / loop.voltage_limit"},
      {"plan_step_ms", "number [1, 100]", "10", "the plan's collocation step"},
      {"reference_tolerance_deg", "number [0, 10]", "0.0572958",
       "how far the reference may leave the previewed one before the plan is given up"},
      {"disturbance_feedforward", "true | false", "true",
       "the observer's disturbance estimate enters as −d̂/b"},
  };
  p.costly = true;  // seconds of planning before every run with a preview: scheduled first
  p.opt_in = true;  // by name only: `all` stays the paper's set (plugin.hpp)
  p.parse = parser<PreviewTrackingParams>(
      [](const config::ConfigNode& section, const LoopFacts& facts, const ControllerSections& parsed) {
        return parse_preview(section, facts, parsed);
      });
  p.make = factory<PreviewTrackingParams>(
      [](const PreviewTrackingParams& s, const LoopFacts&) -> std::unique_ptr<Controller> {
        return std::make_unique<PreviewTrackingController>(s);
      });
  p.period_s = query<PreviewTrackingParams>([](const PreviewTrackingParams& s) { return s.fast.period_s; });
  return p;
}

}  // namespace aero2::ctl
