#include "aero2/sim/plant_model.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace aero2::sim {

SimPlant::SimPlant(const PlantParams& params) : params_(params), rng_(params.seed) {}

void SimPlant::reset(const PlantState& state, double pitch_offset_rad) {
  state_ = state;
  time_ = 0.0;
  pitch_offset_rad_ = pitch_offset_rad;
  rng_.seed(params_.seed);
  noise_.reset();
}

double SimPlant::saturate(double u) const {
  return std::clamp(u, -params_.voltage_limit, params_.voltage_limit);
}

double SimPlant::thrust_voltage(double u) const {
  const double s = params_.delivered_voltage_scale * saturate(u);
  const double dz = params_.dead_zone_v;
  if (dz <= 0.0) return s;
  if (std::abs(s) <= dz) return 0.0;
  return s > 0.0 ? s - dz : s + dz;
}

double SimPlant::acceleration(double pitch, double rate, double u_eff) const {
  const auto& m = params_.model;
  return -m.damping * rate - m.gravity * std::sin(pitch) + m.input_gain * u_eff + params_.imbalance;
}

void SimPlant::rk4_step(double u_eff, double h) {
  const double th = state_.pitch_rad;
  const double om = state_.rate_rad_s;
  const double k1t = om;
  const double k1w = acceleration(th, om, u_eff);
  const double k2t = om + 0.5 * h * k1w;
  const double k2w = acceleration(th + 0.5 * h * k1t, k2t, u_eff);
  const double k3t = om + 0.5 * h * k2w;
  const double k3w = acceleration(th + 0.5 * h * k2t, k3t, u_eff);
  const double k4t = om + h * k3w;
  const double k4w = acceleration(th + h * k3t, k4t, u_eff);
  state_.pitch_rad = th + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
  state_.rate_rad_s = om + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
}

void SimPlant::apply_stops() {
  // An inelastic end stop: the beam is held at the stop and bounces back with a fraction of its speed.
  if (state_.pitch_rad > params_.stop_max_rad) {
    state_.pitch_rad = params_.stop_max_rad;
    if (state_.rate_rad_s > 0.0) state_.rate_rad_s = -params_.stop_restitution * state_.rate_rad_s;
  } else if (state_.pitch_rad < params_.stop_min_rad) {
    state_.pitch_rad = params_.stop_min_rad;
    if (state_.rate_rad_s < 0.0) state_.rate_rad_s = -params_.stop_restitution * state_.rate_rad_s;
  }
}

void SimPlant::advance(double u, double dt) {
  if (!(dt > 0.0)) return;
  const double u_eff = thrust_voltage(u);
  const int n = std::max(1, static_cast<int>(std::ceil(dt / params_.max_substep_s - 1e-9)));
  const double h = dt / n;
  for (int i = 0; i < n; ++i) {
    rk4_step(u_eff, h);
    apply_stops();
  }
  time_ += dt;
}

std::int32_t SimPlant::encoder_counts() {
  double pitch = state_.pitch_rad - pitch_offset_rad_;
  if (params_.noise_std_rad > 0.0) pitch += params_.noise_std_rad * noise_(rng_);
  const double counts = pitch / (2.0 * std::numbers::pi) * params_.encoder_counts_per_rev;
  return static_cast<std::int32_t>(std::floor(counts));
}

double SimPlant::counts_to_rad(std::int32_t counts) const {
  return 2.0 * std::numbers::pi * static_cast<double>(counts) / params_.encoder_counts_per_rev;
}

}  // namespace aero2::sim
