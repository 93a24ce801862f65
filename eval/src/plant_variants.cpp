#include "aero2/eval/plant_variants.hpp"

#include <algorithm>
#include <numbers>
#include <stdexcept>

#include "aero2/sim/plant_config.hpp"

namespace aero2::eval {

const std::vector<PlantVariant>& robustness_variants() {
  // The sizes: inertia ±20 % and imbalance ±0.3 rad/s² (a rest pitch of ±21.5° at 0 V) as issue 15 asks;
  // noise 0.1° std, about half a count of the 2048-count encoder; a 1-V dead-zone, the low-voltage thrust
  // loss the paper reports qualitatively (its linear thrust model overstates small voltages).
  static const std::vector<PlantVariant> variants{
      {"nominal", "the configured plant", 1.0, 0.0, 0.0, 0.0},
      {"inertia+20%", "J_p × 1.2", 1.2, 0.0, 0.0, 0.0},
      {"inertia-20%", "J_p × 0.8", 0.8, 0.0, 0.0, 0.0},
      {"imbalance+0.3", "imbalance +0.3 rad/s²", 1.0, 0.3, 0.0, 0.0},
      {"imbalance-0.3", "imbalance −0.3 rad/s²", 1.0, -0.3, 0.0, 0.0},
      {"noise0.1", "pitch noise σ = 0.1°", 1.0, 0.0, 0.1, 0.0},
      {"deadzone1V", "thrust dead-zone 1 V", 1.0, 0.0, 0.0, 1.0},
  };
  return variants;
}

const PlantVariant& plant_variant(std::string_view name) {
  std::string names;
  for (const auto& v : robustness_variants()) {
    if (v.name == name) return v;
    names += (names.empty() ? "" : ", ") + v.name;
  }
  throw std::invalid_argument("unknown plant variant '" + std::string(name) + "' (one of: " + names + ")");
}

config::SystemConfig with_plant_variant(config::SystemConfig config, const PlantVariant& variant) {
  auto& p = config.sim.plant;
  p.model = sim::scale_inertia(p.model, variant.inertia_scale);
  p.imbalance += variant.imbalance_add;
  p.noise_std_rad = std::max(p.noise_std_rad, variant.noise_std_deg * std::numbers::pi / 180.0);
  p.dead_zone_v = std::max(p.dead_zone_v, variant.dead_zone_v);
  return config;
}

}  // namespace aero2::eval
