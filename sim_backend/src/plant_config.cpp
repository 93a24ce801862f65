#include "aero2/sim/plant_config.hpp"

#include <numbers>

namespace aero2::sim {

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;
}

PitchModel parse_pitch_model(const config::ConfigNode& node) {
  PitchModel m;
  m.gravity = node.number_in("gravity", m.gravity, 0.0, 1e3);
  m.damping = node.number_in("damping", m.damping, 0.0, 1e3);
  m.input_gain = node.number_in("input_gain", m.input_gain, 1e-9, 1e3);
  return m;
}

PlantParams parse_plant(const config::ConfigNode& node, const PitchModel& design_model) {
  PlantParams p;
  p.model = design_model;
  if (auto m = node.optional_child("model")) p.model = parse_pitch_model(*m);
  // A robustness study's beam heavier or lighter than the one identified; the controllers keep designing on
  // the top-level model.
  p.model = scale_inertia(p.model, node.number_in("inertia_scale", 1.0, 0.25, 4.0));
  p.voltage_limit = node.number_in("voltage_limit", p.voltage_limit, 0.1, 48.0);
  p.encoder_counts_per_rev =
      static_cast<int>(node.integer_in("encoder_counts_per_rev", p.encoder_counts_per_rev, 16, 1 << 24));
  p.noise_std_rad = node.number_in("noise_std_deg", 0.0, 0.0, 10.0) * kDeg;
  p.imbalance = node.number_in("imbalance", p.imbalance, -100.0, 100.0);
  const auto stops = node.numbers("stops_deg", {p.stop_min_rad / kDeg, p.stop_max_rad / kDeg}, 2);
  if (!(stops[0] < -40.0 && stops[1] > 40.0)) {
    node.fail("stops_deg", "the mechanical stops must lie outside the ±40° range of the protocol");
  }
  if (stops[0] < -180.0 || stops[1] > 180.0) node.fail("stops_deg", "stops must be within ±180°");
  p.stop_min_rad = stops[0] * kDeg;
  p.stop_max_rad = stops[1] * kDeg;
  p.stop_restitution = node.number_in("stop_restitution", p.stop_restitution, 0.0, 1.0);
  p.dead_zone_v = node.number_in("dead_zone_v", p.dead_zone_v, 0.0, 12.0);
  p.delivered_voltage_scale = node.number_in("delivered_voltage_scale", p.delivered_voltage_scale, 0.1, 2.0);
  p.max_substep_s = node.number_in("max_substep_ms", p.max_substep_s * 1e3, 0.01, 1.0) * 1e-3;
  p.seed = static_cast<std::uint64_t>(node.integer_in("seed", 1, 0, (1LL << 62)));
  return p;
}

}  // namespace aero2::sim
