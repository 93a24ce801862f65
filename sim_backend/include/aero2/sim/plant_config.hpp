// Reads the `plant:` section of a configuration file into PlantParams (not real-time safe).
#pragma once

#include "aero2/config/config_node.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::sim {

// `model:` (top level) holds the identified linear model the controllers design on.
PitchModel parse_pitch_model(const config::ConfigNode& node);

// `plant:` may override the model (to study model mismatch); otherwise the plant is the design model.
PlantParams parse_plant(const config::ConfigNode& node, const PitchModel& design_model);

}  // namespace aero2::sim
