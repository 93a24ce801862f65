// The perturbed plants of the robustness study (aero2-eval --robustness, docs/results.md): the configured
// simulated plant with one thing changed that a real bench changes — a heavier or lighter beam, an
// imbalance, measurement noise, a thrust dead-zone. Only the plant changes: the controllers keep designing on
// the configuration's identified model, as they would on a bench that drifted from its identification.
//
// Not real-time safe.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "aero2/system/system_config.hpp"

namespace aero2::eval {

struct PlantVariant {
  std::string name;         // "inertia+20%" …; what --plant-variant takes
  std::string description;  // what is changed, for the table
  double inertia_scale = 1.0;
  double imbalance_add = 0.0;  // rad/s², added to the configured imbalance
  double noise_std_deg = 0.0;  // at least this much pitch noise
  double dead_zone_v = 0.0;    // at least this much dead-zone
};

// nominal first, then the perturbations, in the order of the robustness table.
const std::vector<PlantVariant>& robustness_variants();

// The variant named `name`; throws std::invalid_argument listing the names otherwise.
const PlantVariant& plant_variant(std::string_view name);

// The configuration with its simulated plant perturbed by `variant`.
config::SystemConfig with_plant_variant(config::SystemConfig config, const PlantVariant& variant);

}  // namespace aero2::eval
