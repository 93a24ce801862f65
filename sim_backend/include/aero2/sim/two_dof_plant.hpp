// The simulated Aero 2 in its 2-DOF configuration: the 2-DOF model (two_dof_model.hpp) with the 1-DOF
// plant's bench effects carried over — per motor the same saturation, delivered-voltage scale and thrust
// dead-zone as SimPlant::thrust_voltage; the pitch's imbalance, mechanical stops and encoder; and a yaw
// encoder (4096 counts/rev, Quanser's pal driver, pal/products/aero2.py) on an unbounded yaw axis.
//
// The same shape as SimPlant: advance() with the two motor voltages (zero-order hold, RK4 sub-steps), encoder
// counts for both axes. Plain data plus arithmetic: no allocation, locking or syscalls; every method is
// real-time safe.
#pragma once

#include <cstdint>
#include <random>

#include "aero2/sim/plant_model.hpp"
#include "aero2/sim/two_dof_model.hpp"

namespace aero2::sim {

struct TwoDofPlantParams {
  TwoDofModel model;
  double voltage_limit = 24.0;              // |v| saturation of each amplifier [V]
  int pitch_encoder_counts_per_rev = 2048;  // as the 1-DOF plant (the paper's ≈0.18°)
  int yaw_encoder_counts_per_rev = 4096;    // encoder 3 of the Aero 2 (pal/products/aero2.py)
  double noise_std_rad = 0.0;               // Gaussian noise on each axis before quantisation
  double imbalance = 0.0;                   // constant pitch acceleration from unbalanced masses [rad/s²]
  double stop_min_rad = -1.0821;            // pitch stops as the 1-DOF plant's (±62°); yaw has none
  double stop_max_rad = 1.0821;
  double stop_restitution = 0.2;
  double dead_zone_v = 0.0;  // per motor, as PlantParams::dead_zone_v
  double delivered_voltage_scale = 1.0;
  double max_substep_s = 1e-3;
  std::uint64_t seed = 1;
};

// A 1-DOF plant's configuration carried over: its pitch model (two_dof_model_from) and every bench effect;
// the yaw encoder is the Aero 2's.
TwoDofPlantParams two_dof_plant_params_from(const PlantParams& one_dof);

struct TwoDofCounts {
  std::int32_t pitch = 0;
  std::int32_t yaw = 0;
};

class TwoDofPlant {
 public:
  explicit TwoDofPlant(const TwoDofPlantParams& params);

  // Puts the helicopter at a state and re-seeds the noise; the encoders read zero at the given offsets.
  void reset(const TwoDofState& state, double pitch_offset_rad = 0.0, double yaw_offset_rad = 0.0);

  // Advances by dt seconds holding motor 0 (pitch rotor) at v_pitch_rotor and motor 1 (yaw rotor) at
  // v_yaw_rotor; each is saturated, scaled and passed through the dead-zone first.
  void advance(double v_pitch_rotor, double v_yaw_rotor, double dt);

  const TwoDofState& state() const { return state_; }
  double time() const { return time_; }
  const TwoDofPlantParams& params() const { return params_; }

  // Both encoders (noise, then truncation like a quadrature counter); the yaw count keeps counting over
  // whole turns.
  TwoDofCounts encoder_counts();
  double pitch_counts_to_rad(std::int32_t counts) const;
  double yaw_counts_to_rad(std::int32_t counts) const;

  // One motor's thrust voltage for a commanded voltage: saturation, delivered scale, dead-zone.
  double thrust_voltage(double v) const;
  TwoDofAcceleration acceleration(const TwoDofState& x, double thrust_pitch_rotor,
                                  double thrust_yaw_rotor) const;

 private:
  void rk4_step(double thrust_p, double thrust_y, double h);
  void apply_pitch_stops();

  TwoDofPlantParams params_;
  TwoDofState state_;
  double time_ = 0.0;
  double pitch_offset_rad_ = 0.0;
  double yaw_offset_rad_ = 0.0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_{0.0, 1.0};
};

}  // namespace aero2::sim
