// Reads the `plant:` section of a configuration file into PlantParams (not real-time safe).
#pragma once

#include "aero2/config/config_node.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::sim {

// The same beam with its moment of inertia J_p scaled by `scale` (> 0): the three coefficients that are
// divided by J_p (gravity = d_S·m·g/J_p, damping = k_d/J_p, input_gain = 2·k_u/J_p in the identified model)
// are divided by `scale`; torques and masses stay. A heavier beam (scale > 1) is slower and swings slower.
// `plant.inertia_scale` and the robustness study's inertia variants (eval/src/plant_variants.cpp).
inline PitchModel scale_inertia(const PitchModel& m, double scale) {
  return {m.gravity / scale, m.damping / scale, m.input_gain / scale};
}

// `model:` (top level) holds the identified linear model the controllers design on.
PitchModel parse_pitch_model(const config::ConfigNode& node);

// `plant:` may override the model (to study model mismatch); otherwise the plant is the design model.
PlantParams parse_plant(const config::ConfigNode& node, const PitchModel& design_model);

}  // namespace aero2::sim
