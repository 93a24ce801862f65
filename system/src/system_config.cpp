#include "aero2/system/system_config.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <stdexcept>

#include "aero2/base/log.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/hal/aero2_backend.hpp"
#include "aero2/hal/can_backend.hpp"
#include "aero2/hal/can_config.hpp"
#include "aero2/sim/plant_config.hpp"
#include "aero2/system/controller_registry.hpp"

namespace aero2::config {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::string format_ms(double seconds) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", seconds * 1e3);
  return text;
}

rt::LoopConfig parse_loop(const ConfigNode& node) {
  rt::LoopConfig c;
  c.base_period_s = node.number_in("base_period_ms", c.base_period_s * 1e3, 0.1, 100.0) * 1e-3;
  c.voltage_limit = node.number_in("voltage_limit", c.voltage_limit, 0.1, 24.0);
  c.pitch_limit_rad = node.number_in("pitch_limit_deg", c.pitch_limit_rad / kDeg, 1.0, 180.0) * kDeg;
  c.switch_slew_v_per_s = node.number_in("switch_slew_v_per_s", c.switch_slew_v_per_s, 0.0, 1e6);
  c.switch_max_rate_rad_s =
      node.number_in("switch_max_rate_deg_s", c.switch_max_rate_rad_s / kDeg, 0.0, 1e4) * kDeg;
  c.switch_max_braking_rate_rad_s =
      node.number_in("switch_max_braking_rate_deg_s", c.switch_max_braking_rate_rad_s / kDeg, 0.0, 1e4) *
      kDeg;
  return c;
}

// `safety:` (docs/safety.md): the braking-envelope filter. The trip the envelope must stay inside is the
// loop's soft limit and, on the Aero 2 backend, that backend's own; the default envelope is 2° inside it.
rt::SafetyConfig parse_safety(const ConfigNode& node, const SystemConfig& c) {
  rt::SafetyConfig s;
  double trip_deg = c.loop.pitch_limit_rad / kDeg;
  std::string trip_name = "loop.pitch_limit_deg";
  if (c.backend == "aero2" && c.aero2.pitch_limit_rad / kDeg < trip_deg) {
    trip_deg = c.aero2.pitch_limit_rad / kDeg;
    trip_name = "aero2.pitch_limit_deg";
  }
  s.enabled = node.boolean("enabled", true);
  s.inertia_error = node.number_in("inertia_error", s.inertia_error, 0.0, 0.8);
  s.voltage_shortfall = node.number_in("voltage_shortfall", s.voltage_shortfall, 0.0, 0.8);
  s.absolute_error_rad_s2 = node.number_in("absolute_model_error", s.absolute_error_rad_s2, 0.0, 10.0);
  s.estimate_imbalance = node.boolean("estimate_imbalance", s.estimate_imbalance);
  s.decay_rate_per_s = node.number_in("decay_rate_per_s", s.decay_rate_per_s, 0.0, 100.0);
  s.initial_rate_rad_s = node.number_in("initial_rate_deg_s", s.initial_rate_rad_s / kDeg, 0.0, 1e4) * kDeg;
  s.gravity = c.model.gravity;
  s.damping = c.model.damping;
  s.input_gain = c.model.input_gain;
  // The default envelope: 2° inside the trip, and 1° inside the widest envelope the margins can protect at
  // the loop's voltage limit (a lower loop.voltage_limit or wider margins narrow it: docs/safety.md).
  const double widest_deg = rt::SafetyFilter::widest_envelope_rad(s, c.loop.voltage_limit) / kDeg;
  if (s.enabled && widest_deg < 2.0) {
    const char* key = node.has("absolute_model_error") ? "absolute_model_error"
                      : node.has("inertia_error")      ? "inertia_error"
                      : node.has("voltage_shortfall")  ? "voltage_shortfall"
                                                       : "absolute_model_error";
    node.fail(key,
              "with these model-error margins full voltage (loop.voltage_limit) cannot keep the "
              "worst-case beam from any envelope's edge");
  }
  const double edge_deg = std::min(trip_deg - 2.0, widest_deg - 1.0);
  const auto envelope = node.numbers("envelope_deg", {-edge_deg, edge_deg}, 2);
  if (!(envelope[0] < 0.0 && envelope[1] > 0.0))
    node.fail("envelope_deg", "the envelope [min, max] must contain 0 (min < 0 < max)");
  if (!(envelope[0] > -(trip_deg - 1.0) && envelope[1] < trip_deg - 1.0)) {
    char text[160];
    std::snprintf(text, sizeof text, "the envelope must lie more than 1 deg inside the trip %s (%g deg)",
                  trip_name.c_str(), trip_deg);
    node.fail("envelope_deg", text);
  }
  s.envelope_min_rad = envelope[0] * kDeg;
  s.envelope_max_rad = envelope[1] * kDeg;
  const auto window_ms = [&](const char* key, double seconds, double lo_ms, double hi_ms) {
    const double v = node.number_in(key, seconds * 1e3, lo_ms, hi_ms) * 1e-3;
    if (std::lround(v / c.loop.base_period_s) < 1)
      node.fail(key, "must span at least one base tick (loop.base_period_ms)");
    return v;
  };
  s.rate_window_s = window_ms("rate_window_ms", s.rate_window_s, 0.1, 500.0);
  s.rate_smoothing_s = window_ms("rate_smoothing_ms", s.rate_smoothing_s, 0.1, 500.0);
  if (std::lround(s.rate_window_s / c.loop.base_period_s) +
          std::lround(s.rate_smoothing_s / c.loop.base_period_s) >=
      static_cast<long>(rt::SafetyFilter::kHistory))
    node.fail("rate_smoothing_ms", "rate_window_ms and rate_smoothing_ms must together span fewer than " +
                                       std::to_string(rt::SafetyFilter::kHistory) + " base ticks");
  // Default: half a second, or what the history holds at a short base period.
  s.imbalance_window_s = std::min(
      s.imbalance_window_s, 0.5 * static_cast<double>(rt::SafetyFilter::kHistory - 2) * c.loop.base_period_s);
  s.imbalance_window_s =
      node.number_in("imbalance_window_ms", s.imbalance_window_s * 1e3, 0.1, 5000.0) * 1e-3;
  const long half_span = std::lround(s.imbalance_window_s / c.loop.base_period_s);
  if (s.estimate_imbalance &&
      (half_span < 1 || 2 * half_span >= static_cast<long>(rt::SafetyFilter::kHistory)))
    node.fail("imbalance_window_ms", "must span 1 to " +
                                         std::to_string((rt::SafetyFilter::kHistory - 1) / 2) +
                                         " base ticks (loop.base_period_ms)");
  const int counts = c.backend == "aero2" ? c.aero2.pitch_counts_per_rev
                     : c.backend == "can" ? c.can.map.pitch_counts_per_rev
                                          : c.sim.plant.encoder_counts_per_rev;
  s.pitch_quantum_rad = 2.0 * std::numbers::pi / counts;
  try {
    (void)rt::SafetyFilter(s, c.loop.base_period_s, c.loop.voltage_limit);
  } catch (const std::invalid_argument& e) {
    node.fail(node.has("envelope_deg") ? "envelope_deg" : "absolute_model_error", e.what());
  }
  return s;
}

// A plug-in's section (ControllerPlugin::section_path(): "controllers.lqi", "identification"); an absent
// optional section is nullopt, an absent other one an empty mapping at its path (all defaults).
std::optional<ConfigNode> section_node(const ConfigNode& root, const ctl::ControllerPlugin& plugin) {
  const std::string path = plugin.section_path();
  ConfigNode node = root;
  std::size_t from = 0;
  for (std::size_t dot = path.find('.'); dot != std::string::npos; dot = path.find('.', from)) {
    node = node.child_or_empty(std::string_view(path).substr(from, dot - from));
    from = dot + 1;
  }
  const std::string_view last = std::string_view(path).substr(from);
  if (plugin.optional_section) return node.optional_child(last);
  return node.child_or_empty(last);
}

SystemConfig parse(const ConfigDocument& doc) {
  const ConfigNode root = doc.root();
  SystemConfig c;
  c.model = sim::parse_pitch_model(root.child_or_empty("model"));
  c.backend = root.choice("backend", "sim", {"sim", "aero2", "can"});
  c.loop = parse_loop(root.child_or_empty("loop"));
  c.sim.plant = sim::parse_plant(root.child_or_empty("plant"), c.model);
  c.aero2 = hal::parse_aero2(root.child_or_empty("aero2"), c.backend == "aero2", c.loop.base_period_s);
  c.can = hal::parse_can(root.child_or_empty("can"), c.sim.plant.encoder_counts_per_rev, c.loop.base_period_s,
                         c.loop.voltage_limit);
  if (c.loop.voltage_limit > c.sim.plant.voltage_limit) {
    root.child_or_empty("plant").fail(
        "voltage_limit", "the amplifier's limit must not be below the safety clamp loop.voltage_limit");
  }
  c.loop.safety = parse_safety(root.child_or_empty("safety"), c);
  const auto names = controller_names();
  c.controller = root.choice("controller", "lqi", names);
  c.daemon = daemon::parse_daemon_params(root, c.loop.pitch_limit_rad / kDeg, c.backend != "sim");
  c.log_level = parse_log_level(root);
  // Every registered controller's section, in registry order (a later one may use an earlier one's: external
  // and identify take controllers.lqi's design), each given the loop's facts.
  const ctl::LoopFacts facts = c.facts();
  const auto plugins = registered_controllers();
  for (const auto& plugin : plugins) {
    if (!plugin.parse) continue;
    const auto section = section_node(root, plugin);
    if (section) c.controllers.put(plugin.name, plugin.parse(*section, facts, c.controllers));
  }
  // The selected controller must be configured and buildable before anything runs.
  for (const auto& plugin : plugins) {
    if (plugin.name != c.controller) continue;
    const ctl::ControllerSettings* settings = c.controllers.find(plugin.name);
    if (!plugin_configured(plugin, settings)) {
      root.fail("controller", plugin.name + " needs a " + plugin.section_path() + " section" +
                                  (plugin.needs.empty() ? std::string() : " (" + plugin.needs + ")"));
    }
    if (settings != nullptr && plugin.check_selected) plugin.check_selected(*settings);
  }
  // Each controller runs every N-th base tick (ctl::whole_ticks): a period that is no whole multiple cannot
  // be run (the loop would refuse it later without the file and line).
  for (const auto& plugin : plugins) {
    const ctl::ControllerSettings* settings = c.controllers.find(plugin.name);
    if (settings == nullptr || !plugin.period_s) continue;
    const double period_s = plugin.period_s(*settings);
    if (!(period_s > 0.0) || ctl::whole_ticks(period_s, c.loop.base_period_s) != 0) continue;
    const ConfigNode section = *section_node(root, plugin);
    if (section.has("period_ms")) {
      section.fail("period_ms", "period " + format_ms(period_s) +
                                    " ms is not a whole multiple of loop.base_period_ms (" +
                                    format_ms(c.loop.base_period_s) + " ms)");
    }
    // The controller's period is its default (or the policy's): the base tick is the key that was set.
    const ConfigNode loop = root.child_or_empty("loop");
    const std::string what = plugin.section_path() + " runs every " + format_ms(period_s) +
                             " ms (its default), not a whole multiple of " + format_ms(c.loop.base_period_s) +
                             " ms";
    if (loop.has("base_period_ms")) loop.fail("base_period_ms", what);
    section.fail("period_ms", what);
  }
  doc.reject_unknown_keys();
  return c;
}

}  // namespace

std::string parse_log_level(const ConfigNode& root) {
  return root.child_or_empty("log").choice("level", "info", log::level_names());
}

SystemConfig load_system_config(const std::filesystem::path& file) {
  SystemConfig c = parse(ConfigDocument::load_file(file));
  c.file = file;
  return c;
}

SystemConfig load_system_config_string(std::string_view text, const std::filesystem::path& pretend_file) {
  SystemConfig c = parse(ConfigDocument::load_string(text, pretend_file));
  c.file = pretend_file;
  return c;
}

std::unique_ptr<hal::Backend> make_sim_backend(const SystemConfig& config) {
  return std::make_unique<hal::SimBackend>(config.sim);
}

std::unique_ptr<hal::Backend> make_backend(const SystemConfig& config) {
  if (config.backend == "sim") return make_sim_backend(config);
  if (config.backend == "aero2") return std::make_unique<hal::Aero2Backend>(config.aero2);
  if (config.backend == "can")
    return std::make_unique<hal::CanBackend>(config.can, config.loop.base_period_s);
  throw ConfigError(config.file.string() + ": backend: '" + config.backend +
                    "' is not available in this build");
}

}  // namespace aero2::config
