#include "aero2/sim/two_dof_plant.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace aero2::sim {

TwoDofPlantParams two_dof_plant_params_from(const PlantParams& one_dof) {
  TwoDofPlantParams p;
  p.model = two_dof_model_from(one_dof.model);
  p.voltage_limit = one_dof.voltage_limit;
  p.pitch_encoder_counts_per_rev = one_dof.encoder_counts_per_rev;
  p.noise_std_rad = one_dof.noise_std_rad;
  p.imbalance = one_dof.imbalance;
  p.stop_min_rad = one_dof.stop_min_rad;
  p.stop_max_rad = one_dof.stop_max_rad;
  p.stop_restitution = one_dof.stop_restitution;
  p.dead_zone_v = one_dof.dead_zone_v;
  p.delivered_voltage_scale = one_dof.delivered_voltage_scale;
  p.max_substep_s = one_dof.max_substep_s;
  p.seed = one_dof.seed;
  return p;
}

TwoDofPlant::TwoDofPlant(const TwoDofPlantParams& params) : params_(params), rng_(params.seed) {}

void TwoDofPlant::reset(const TwoDofState& state, double pitch_offset_rad, double yaw_offset_rad) {
  state_ = state;
  time_ = 0.0;
  pitch_offset_rad_ = pitch_offset_rad;
  yaw_offset_rad_ = yaw_offset_rad;
  rng_.seed(params_.seed);
  noise_.reset();
}

double TwoDofPlant::thrust_voltage(double v) const {
  // SimPlant::thrust_voltage's map, per motor (tests/test_two_dof_plant.cpp checks they agree).
  const double s =
      params_.delivered_voltage_scale * std::clamp(v, -params_.voltage_limit, params_.voltage_limit);
  const double dz = params_.dead_zone_v;
  if (dz <= 0.0) return s;
  if (std::abs(s) <= dz) return 0.0;
  return s > 0.0 ? s - dz : s + dz;
}

TwoDofAcceleration TwoDofPlant::acceleration(const TwoDofState& x, double thrust_pitch_rotor,
                                             double thrust_yaw_rotor) const {
  return two_dof_acceleration(params_.model, x, thrust_pitch_rotor, thrust_yaw_rotor, params_.imbalance);
}

void TwoDofPlant::rk4_step(double thrust_p, double thrust_y, double h) {
  auto deriv = [&](const TwoDofState& x) {
    const TwoDofAcceleration acc = acceleration(x, thrust_p, thrust_y);
    return TwoDofState{x.pitch_rate_rad_s, x.yaw_rate_rad_s, acc.pitch, acc.yaw};
  };
  auto along = [](const TwoDofState& x, const TwoDofState& k, double s) {
    return TwoDofState{x.pitch_rad + s * k.pitch_rad, x.yaw_rad + s * k.yaw_rad,
                       x.pitch_rate_rad_s + s * k.pitch_rate_rad_s, x.yaw_rate_rad_s + s * k.yaw_rate_rad_s};
  };
  const TwoDofState x = state_;
  const TwoDofState k1 = deriv(x);
  const TwoDofState k2 = deriv(along(x, k1, 0.5 * h));
  const TwoDofState k3 = deriv(along(x, k2, 0.5 * h));
  const TwoDofState k4 = deriv(along(x, k3, h));
  const double w = h / 6.0;
  state_.pitch_rad =
      x.pitch_rad + w * (k1.pitch_rad + 2.0 * k2.pitch_rad + 2.0 * k3.pitch_rad + k4.pitch_rad);
  state_.yaw_rad = x.yaw_rad + w * (k1.yaw_rad + 2.0 * k2.yaw_rad + 2.0 * k3.yaw_rad + k4.yaw_rad);
  state_.pitch_rate_rad_s = x.pitch_rate_rad_s + w * (k1.pitch_rate_rad_s + 2.0 * k2.pitch_rate_rad_s +
                                                      2.0 * k3.pitch_rate_rad_s + k4.pitch_rate_rad_s);
  state_.yaw_rate_rad_s = x.yaw_rate_rad_s + w * (k1.yaw_rate_rad_s + 2.0 * k2.yaw_rate_rad_s +
                                                  2.0 * k3.yaw_rate_rad_s + k4.yaw_rate_rad_s);
}

void TwoDofPlant::apply_pitch_stops() {
  // As SimPlant: held at the stop, bouncing back with a fraction of its speed. Yaw turns freely.
  if (state_.pitch_rad > params_.stop_max_rad) {
    state_.pitch_rad = params_.stop_max_rad;
    if (state_.pitch_rate_rad_s > 0.0) state_.pitch_rate_rad_s *= -params_.stop_restitution;
  } else if (state_.pitch_rad < params_.stop_min_rad) {
    state_.pitch_rad = params_.stop_min_rad;
    if (state_.pitch_rate_rad_s < 0.0) state_.pitch_rate_rad_s *= -params_.stop_restitution;
  }
}

void TwoDofPlant::advance(double v_pitch_rotor, double v_yaw_rotor, double dt) {
  if (!(dt > 0.0)) return;
  const double thrust_p = thrust_voltage(v_pitch_rotor);
  const double thrust_y = thrust_voltage(v_yaw_rotor);
  const int n = std::max(1, static_cast<int>(std::ceil(dt / params_.max_substep_s - 1e-9)));
  const double h = dt / n;
  for (int i = 0; i < n; ++i) {
    rk4_step(thrust_p, thrust_y, h);
    apply_pitch_stops();
  }
  time_ += dt;
}

TwoDofCounts TwoDofPlant::encoder_counts() {
  double pitch = state_.pitch_rad - pitch_offset_rad_;
  double yaw = state_.yaw_rad - yaw_offset_rad_;
  if (params_.noise_std_rad > 0.0) {
    pitch += params_.noise_std_rad * noise_(rng_);
    yaw += params_.noise_std_rad * noise_(rng_);
  }
  constexpr double kTurn = 2.0 * std::numbers::pi;
  return TwoDofCounts{
      static_cast<std::int32_t>(std::floor(pitch / kTurn * params_.pitch_encoder_counts_per_rev)),
      static_cast<std::int32_t>(std::floor(yaw / kTurn * params_.yaw_encoder_counts_per_rev))};
}

double TwoDofPlant::pitch_counts_to_rad(std::int32_t counts) const {
  return 2.0 * std::numbers::pi * static_cast<double>(counts) / params_.pitch_encoder_counts_per_rev;
}

double TwoDofPlant::yaw_counts_to_rad(std::int32_t counts) const {
  return 2.0 * std::numbers::pi * static_cast<double>(counts) / params_.yaw_encoder_counts_per_rev;
}

}  // namespace aero2::sim
