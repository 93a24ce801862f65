// Reads the `can:` section of a configuration file into CanParams (not real-time safe). Every key is listed
// in docs/can.md; errors name file, line and key like every other section.
#pragma once

#include "aero2/can/can_params.hpp"
#include "aero2/config/config_node.hpp"

namespace aero2::hal {

// plant_counts_per_rev: plant.encoder_counts_per_rev, the default of scaling.pitch_counts_per_rev.
// base_period_s and voltage_limit come from the `loop:` section (lockstep needs the plant to step one base
// period per command; the voltage scale must carry the clamp).
CanParams parse_can(const config::ConfigNode& node, int plant_counts_per_rev, double base_period_s,
                    double voltage_limit);

}  // namespace aero2::hal
