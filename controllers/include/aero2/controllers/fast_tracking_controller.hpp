// Near-time-optimal tracking ("fast"): a time-optimal trajectory planned on the nonlinear model at each
// set-point change, followed with feedforward plus LQ state feedback and an integrator (docs/fast.md).
//
// At a reference change the controller plans, from where its trajectory is now, the bang-bang transition with
// a fraction of the voltage limit (plan_voltage_fraction 0.95 for the push, brake_voltage_fraction 0.85 for
// the braking): full planned voltage towards the target, then against it, switching in the tick (with a
// fractional voltage in that tick) that makes the model's rate reach zero at the target. The plan is the
// model's own response to that voltage sequence at the controller's period, so the trajectory (θ_ref, ω_ref)
// and its feedforward u_ff are consistent. Each update then applies
//
//   u = u_ff + k_θ·(θ_ref − θ) + k_ω·(ω_ref − ω̂) + k_i·∫(θ_ref − θ) dt
//
// with the gains of the paper's LQI design (Q, R) and ω̂ from the LQI's observer on [θ, ω, d]; d̂ (imbalance
// and model error) enters the plan and the holding voltage. The integrator holds while a plan runs (its error
// is the plan's, not an offset) and while the output saturates, so the law is offset-free at rest without
// winding up in transitions. The voltage left above the planned fraction is the feedback's margin for model
// error (inertia, thrust).
//
// No preview: the plan starts when the reference changes. Construction is not real-time safe; reset(),
// update() and the planning inside update() are (fixed-size arithmetic, bounded loops: a plan costs at most
// max_plan_iterations shots of at most max_plan_s / period RK4 steps).
#pragma once

#include <Eigen/Dense>
#include <array>
#include <cstdint>
#include <limits>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/loop_facts.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

struct FastTrackingParams {
  sim::PitchModel model;  // design and planning model
  double period_s = 0.002;
  double voltage_limit = LoopFacts{}.voltage_limit;
  // Planned |u| of the push towards the target and of the braking, as fractions of voltage_limit. The rest is
  // the feedback's margin; braking keeps more of it, because a beam that lags its plan (heavier than the
  // model) is still short of the target when the plan stops and must not be braked past it.
  double plan_voltage_fraction = 0.95;
  double brake_voltage_fraction = 0.85;
  std::array<double, 3> q{10.0, 1.0, 100.0};  // LQ weights for [θ, ω, ∫e] of the tracking feedback
  double r = 0.001;
  std::vector<double> observer_poles{-4.0, -5.0, -6.0};  // continuous-time, rad/s
  double max_plan_s = 4.0;                               // longest transition a plan may take
  int max_plan_iterations = 40;                          // shooting iterations per plan
};

// Reads controllers.fast; the design model and the voltage limit are the loop's (facts).
FastTrackingParams parse_fast_tracking(const config::ConfigNode& node, const LoopFacts& facts);

class FastTrackingController final : public Controller {
 public:
  explicit FastTrackingController(const FastTrackingParams& params);

  std::string_view name() const noexcept override { return "fast"; }
  double period_s() const noexcept override { return params_.period_s; }
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  // Tracking mode: the observer follows the plant on the applied voltage, the trajectory sits on the
  // estimated state (no plan) and the integrator reproduces the commanded voltage, so a switch into `fast`
  // continues from what the plant is doing; a set-point away from there is then planned from the motion.
  void track(const ControlInput& input) noexcept override;

  // For tests and docs.
  const Eigen::RowVector3d& gain() const { return k_; }
  bool planning() const noexcept { return plan_.active; }
  double planned_switch_ticks() const noexcept { return plan_.switch_ticks; }
  std::uint64_t plans() const noexcept { return plans_; }

 private:
  struct Trajectory {
    double pitch = 0.0;
    double rate = 0.0;
  };
  struct Plan {
    bool active = false;
    double target = 0.0;
    double direction = 0.0;     // +1 up, −1 down
    double switch_ticks = 0.0;  // whole ticks at +voltage, then the fraction in the switching tick
    std::int64_t tick = 0;      // ticks of the plan executed
  };

  double planned_voltage(const Plan& plan, std::int64_t tick) const noexcept;
  Trajectory step(const Trajectory& x, double u) const noexcept;
  // Where the trajectory comes to rest for a switch after `switch_ticks` (the plan's shooting function).
  double stop_pitch(const Trajectory& from, double direction, double switch_ticks) const noexcept;
  void start_plan(double target) noexcept;
  double hold_voltage(double pitch) const noexcept;
  double estimate_rate(double pitch, double applied_voltage) noexcept;

  FastTrackingParams params_;
  Eigen::RowVector3d k_;  // u_fb = −k·[θ − θ_ref, ω − ω_ref, −∫(θ_ref − θ)] (LQI convention)
  Eigen::Vector3d observer_gain_;                    // current-estimator form at period_s
  Eigen::Vector3d x_hat_ = Eigen::Vector3d::Zero();  // [θ, ω, d]
  double plan_voltage_ = 0.0;                        // |u| of the push towards the target
  double brake_voltage_ = 0.0;                       // |u| of the braking that follows
  std::int64_t max_plan_ticks_ = 0;

  Trajectory ref_;  // the planned trajectory now
  Plan plan_;
  double reference_ = 0.0;    // the set-point the trajectory goes to or holds
  double integral_ = 0.0;     // ∫(θ_ref − θ) dt
  double disturbance_ = 0.0;  // d̂ frozen at the start of a plan
  bool first_update_ = true;
  // This controller's previous output, NaN after reset() or track(): when the loop applied less than it
  // (the safety filter, docs/safety.md), the integrator holds in that direction as under saturation.
  double last_output_ = std::numeric_limits<double>::quiet_NaN();
  std::uint64_t plans_ = 0;
  // Loop time of the last track() (NaN: none since the last update or reset): reset() right after tracking
  // keeps the tracked state.
  double track_time_ = std::numeric_limits<double>::quiet_NaN();
};

}  // namespace aero2::ctl
