// The paper's nonlinear 1-DOF pitch model of the Quanser Aero 2 (Schäfer et al., eq. 1) with the bench
// effects that matter for control: voltage saturation, encoder quantisation, measurement noise, beam
// imbalance, mechanical pitch stops and an optional thrust dead-zone.
//
//   dθ/dt = ω
//   dω/dt = -damping·ω - gravity·sin θ + input_gain·thrust(u) + imbalance
//
// with gravity = d_S·m·g/J_p, damping = k_d/J_p, input_gain = 2·k_u (Schäfer et al., Sec. II-A).
//
// SimPlant is plain data plus arithmetic: no allocation, no locking, no syscalls, so every method is
// real-time safe. It is used by the HAL's sim backend, the PPO trainer's environment, the emulated libhil and
// the standalone CAN plant node.
#pragma once

#include <cstdint>
#include <random>

namespace aero2::sim {

// Linear model parameters as identified in the paper (Schäfer et al., Sec. II-A: A = [[0, 1], [−0.8185,
// −0.0503]], b = [0, 0.0682]); also what the controllers design on.
struct PitchModel {
  double gravity = 0.8185;     // d_S·m·g/J_p [1/s²]
  double damping = 0.0503;     // k_d/J_p [1/s]
  double input_gain = 0.0682;  // 2·k_u [rad/(s²·V)]
};

struct PlantParams {
  PitchModel model;
  double voltage_limit = 24.0;        // |u| saturation at the amplifier [V]
  int encoder_counts_per_rev = 2048;  // paper's ≈0.18° resolution; the Aero 2 manual says 2880
  double noise_std_rad = 0.0;         // Gaussian noise added to the pitch before quantisation
  double imbalance = 0.0;             // constant angular acceleration from unbalanced masses [rad/s²]
  double stop_min_rad = -1.0821;      // mechanical stops (default ±62°), outside the ±40° range of use
  double stop_max_rad = 1.0821;
  double stop_restitution = 0.2;  // fraction of |ω| kept (reversed) when the beam hits a stop
  double dead_zone_v = 0.0;       // |u| below this produces no thrust; above, thrust ∝ (|u| − dead_zone)
  // Fraction of the commanded voltage the motors really get (after saturation): an amplifier or a supply
  // weaker than the loop believes (docs/safety.md's mismatch case). 1: as commanded.
  double delivered_voltage_scale = 1.0;
  double max_substep_s = 1e-3;  // RK4 internal step bound
  std::uint64_t seed = 1;       // noise seed: a run is reproducible for a given seed
};

struct PlantState {
  double pitch_rad = 0.0;
  double rate_rad_s = 0.0;
};

class SimPlant {
 public:
  explicit SimPlant(const PlantParams& params);

  // Puts the beam at a state and re-seeds the noise; the encoder reads zero at pitch_offset_rad like a bench
  // whose encoders were zeroed at that pitch (default: zeroed at rest at 0).
  void reset(const PlantState& state, double pitch_offset_rad = 0.0);

  // Advances the plant by dt seconds holding the voltage u (zero-order hold), in RK4 sub-steps of at most
  // max_substep_s. The voltage is saturated first.
  void advance(double u, double dt);

  const PlantState& state() const { return state_; }
  double time() const { return time_; }
  const PlantParams& params() const { return params_; }

  // Encoder counts of the current pitch (noise, then quantisation by truncation, like a quadrature counter).
  std::int32_t encoder_counts();
  double counts_to_rad(std::int32_t counts) const;
  // Angular acceleration for a state and voltage: the model's right-hand side (exposed for tests and the
  // emulated hardware's current model).
  double acceleration(double pitch, double rate, double u) const;
  double saturate(double u) const;
  double thrust_voltage(double u) const;  // saturation, then dead-zone

 private:
  void rk4_step(double u_eff, double h);
  void apply_stops();

  PlantParams params_;
  PlantState state_;
  double time_ = 0.0;
  double pitch_offset_rad_ = 0.0;
  std::mt19937_64 rng_;
  std::normal_distribution<double> noise_{0.0, 1.0};
};

}  // namespace aero2::sim
