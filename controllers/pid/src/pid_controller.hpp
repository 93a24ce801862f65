// The worked example of docs/controllers.md, "Adding a controller": a PID on the pitch with gravity
// feed-forward, its gains placed on the identified model (the loop's facts), run through the same registry,
// builder and loop as LQI, MPC and PPO. A plug-in of its own (pid_plugin.cpp, README.md): registered when
// AERO2_EXAMPLE_CONTROLLERS is on (the default), configured only by a controllers.pid section, so that the
// paper's set (aero2-eval --controller all on configs/sim.yaml) stays the paper's.
//
// Model (docs/lqi.md): θ'' = −gravity·sin θ − damping·θ' + input_gain·u. Linearised, the loop with
//   u = (gravity/input_gain)·sin r + Kp·(r − θ) + Ki·∫(r − θ) − Kd·θ'
// has the characteristic polynomial s³ + (damping + b·Kd)s² + (gravity + b·Kp)s + b·Ki, b = input_gain,
// set here to (s + p)³: a triple pole at −p.
//
// Real-time rules (controller.hpp): the constructor designs, reset()/update()/track() only do arithmetic.
#pragma once

#include <algorithm>
#include <cmath>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

struct PidParams {
  sim::PitchModel model;                             // the loop's (facts)
  double voltage_limit = LoopFacts{}.voltage_limit;  // the output saturates here; the integrator stops
  double period_s = 0.01;
  double pole_rad_s = 1.5;      // the triple closed-loop pole −p
  double rate_filter_s = 0.05;  // first-order filter on the differenced pitch
};

// Reads controllers.pid (README.md) against the loop's facts; the gains must come out positive.
PidParams parse_pid(const config::ConfigNode& node, const LoopFacts& facts);

class PidController final : public Controller {
 public:
  explicit PidController(const PidParams& p) : p_(p) {
    const double b = p.model.input_gain;
    const double s = p.pole_rad_s;
    kd_ = (3.0 * s - p.model.damping) / b;
    kp_ = (3.0 * s * s - p.model.gravity) / b;
    ki_ = s * s * s / b;
    alpha_ = p.period_s / (p.rate_filter_s + p.period_s);
  }

  std::string_view name() const noexcept override { return "pid"; }
  double period_s() const noexcept override { return p_.period_s; }

  void reset(const ControlInput& in) noexcept override {
    last_pitch_ = in.pitch_rad;
    rate_ = 0.0;
    // Bumpless: the integrator takes the value for which the first output is the applied voltage.
    const double without_i = feedforward(in.reference_rad) + kp_ * (in.reference_rad - in.pitch_rad);
    integral_ = ki_ != 0.0 ? (in.applied_voltage - without_i) / ki_ : 0.0;
  }

  ControlOutput update(const ControlInput& in) noexcept override {
    rate_ += alpha_ * ((in.pitch_rad - last_pitch_) / p_.period_s - rate_);
    last_pitch_ = in.pitch_rad;
    const double e = in.reference_rad - in.pitch_rad;
    const double u = feedforward(in.reference_rad) + kp_ * e + ki_ * integral_ - kd_ * rate_;
    const double clamped = std::clamp(u, -p_.voltage_limit, p_.voltage_limit);
    if (u == clamped || (u > clamped) != (e > 0.0)) integral_ += e * p_.period_s;  // no windup
    return {clamped, UpdateStatus::ok};
  }

  void track(const ControlInput& in) noexcept override { last_pitch_ = in.pitch_rad; }

 private:
  double feedforward(double r) const noexcept { return p_.model.gravity / p_.model.input_gain * std::sin(r); }

  PidParams p_;
  double kp_ = 0.0, ki_ = 0.0, kd_ = 0.0, alpha_ = 1.0;
  double integral_ = 0.0, last_pitch_ = 0.0, rate_ = 0.0;
};

}  // namespace aero2::ctl
