#include "aero2/controllers/preview_tracking_controller.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/preview_plan.hpp"

namespace aero2::ctl {

PreviewTrackingController::PreviewTrackingController(const PreviewTrackingParams& params)
    : params_(params), fast_(params.fast) {
  k_ = fast_.gain();
  observer_gain_ =
      pitch_observer_gain(params_.fast.model, params_.fast.period_s, params_.fast.observer_poles);
}

void PreviewTrackingController::set_preview(const ReferencePreview& preview) {
  plan_reference_.clear();
  plan_pitch_.clear();
  plan_rate_.clear();
  plan_voltage_.clear();
  plan_error_rad_ = 0.0;
  plan_solve_s_ = 0.0;
  if (preview.reference_rad.size() < 2 || !(preview.step_s > 0.0)) return;

  // Resample the preview at the plan's step (linear between the preview's samples).
  const double total = preview.step_s * static_cast<double>(preview.reference_rad.size() - 1);
  const auto nodes = static_cast<std::size_t>(std::llround(total / params_.plan_step_s)) + 1;
  const double h = total / static_cast<double>(nodes - 1);
  std::vector<double> r(nodes);
  for (std::size_t k = 0; k < nodes; ++k) {
    const double s = static_cast<double>(k) * h / preview.step_s;
    const auto i = std::min(static_cast<std::size_t>(s), preview.reference_rad.size() - 2);
    const double f = std::clamp(s - static_cast<double>(i), 0.0, 1.0);
    r[k] = preview.reference_rad[i] + f * (preview.reference_rad[i + 1] - preview.reference_rad[i]);
  }

  PreviewProblem problem;
  problem.plant.model = params_.fast.model;  // the design model: no imbalance, no dead zone known
  problem.plant.voltage_limit = params_.fast.voltage_limit;
  problem.voltage_limit = params_.voltage_fraction * params_.fast.voltage_limit;
  problem.step_s = h;
  problem.reference_rad = r;
  problem.start_pitch_rad = r.front();
  const PreviewPlan plan = plan_preview(problem);
  plan_solve_s_ = plan.solve_s;
  if (!plan.converged) return;  // no plan: `fast` runs (the evaluation reports it as the plan's absence)
  plan_start_s_ = preview.start_time_s;
  plan_step_s_ = h;
  plan_reference_ = std::move(r);
  plan_pitch_ = plan.pitch_rad;
  plan_rate_ = plan.rate_rad_s;
  plan_voltage_ = plan.voltage;
  plan_error_rad_ = plan.mean_abs_error_rad;
}

bool PreviewTrackingController::on_plan(double t, double reference, Sample& out) const noexcept {
  if (plan_pitch_.empty() || abandoned_) return false;
  const double s = (t - plan_start_s_) / plan_step_s_;
  const double last = static_cast<double>(plan_pitch_.size() - 1);
  if (!(s >= 0.0) || s > last) return false;
  const auto i = std::min(static_cast<std::size_t>(s), plan_pitch_.size() - 2);
  const double f = std::clamp(s - static_cast<double>(i), 0.0, 1.0);
  // The loop's reference must be the previewed one: between the two neighbouring samples (a step falls
  // between them), within the tolerance (the curvature of a sine between samples).
  const double lo = std::min(plan_reference_[i], plan_reference_[i + 1]) - params_.reference_tolerance_rad;
  const double hi = std::max(plan_reference_[i], plan_reference_[i + 1]) + params_.reference_tolerance_rad;
  if (reference < lo || reference > hi) return false;
  out.pitch = plan_pitch_[i] + f * (plan_pitch_[i + 1] - plan_pitch_[i]);
  out.rate = plan_rate_[i] + f * (plan_rate_[i + 1] - plan_rate_[i]);
  out.voltage = plan_voltage_[i] + f * (plan_voltage_[i + 1] - plan_voltage_[i]);
  return true;
}

double PreviewTrackingController::estimate(double pitch, double applied_voltage) noexcept {
  // The observer of `fast` and the LQI: one midpoint step of the model on the applied voltage, corrected.
  const auto& m = params_.fast.model;
  const double h = params_.fast.period_s;
  const double th = x_hat_(0);
  const double om = x_hat_(1);
  const double d = x_hat_(2);
  const auto accel = [&](double t, double w) {
    return -m.damping * w - m.gravity * std::sin(t) + m.input_gain * applied_voltage + d;
  };
  const double a1 = accel(th, om);
  const double om_mid = om + 0.5 * h * a1;
  const double a2 = accel(th + 0.5 * h * om, om_mid);
  const Eigen::Vector3d pred(th + h * om_mid, om + h * a2, d);
  x_hat_ = pred + observer_gain_ * (pitch - pred(0));
  return x_hat_(1);
}

void PreviewTrackingController::reset(const ControlInput& input) noexcept {
  abandoned_ = false;
  following_ = false;
  first_update_ = true;
  last_output_ = std::numeric_limits<double>::quiet_NaN();
  x_hat_ << input.pitch_rad, 0.0, 0.0;
  fast_.reset(input);
  // The integrator starts empty: the plan's own voltage is the start (at rest at the plan's start it is what
  // the optimum applies at once). Not bumpless onto a plan (bumpless() says so); `fast` is.
  integral_ = 0.0;
}

void PreviewTrackingController::track(const ControlInput& input) noexcept {
  fast_.track(input);
  (void)estimate(input.pitch_rad, input.applied_voltage);
  following_ = false;
}

ControlOutput PreviewTrackingController::update(const ControlInput& input) noexcept {
  const double pitch = input.pitch_rad;
  double rate = x_hat_(1);
  if (first_update_) {
    first_update_ = false;
  } else {
    rate = estimate(pitch, input.applied_voltage);
  }
  Sample s;
  if (!on_plan(input.time_s, input.reference_rad, s)) {
    // Leaving the plan inside its span means the reference is not the previewed one: do not come back to it.
    if (following_ && !plan_pitch_.empty()) abandoned_ = true;
    if (following_) fast_.reset(input);  // it tracked the plant until the previous tick: bumpless
    following_ = false;
    const ControlOutput out = fast_.update(input);
    last_output_ = out.voltage;
    return out;
  }
  following_ = true;
  const double limit = params_.fast.voltage_limit;
  const double e_pitch = s.pitch - pitch;
  const double e_rate = s.rate - rate;
  const double d_ff = params_.disturbance_feedforward ? x_hat_(2) / params_.fast.model.input_gain : 0.0;
  const double u_unsat = s.voltage - d_ff + k_(0) * e_pitch + k_(1) * e_rate - k_(2) * integral_;
  // Conditional integration (as `fast` and the LQI): hold while saturated, or held back by the safety
  // filter, in the direction the error pushes.
  const double push = -k_(2) * e_pitch;
  const bool held_high = input.applied_voltage < last_output_ - kHeldTolerance;
  const bool held_low = input.applied_voltage > last_output_ + kHeldTolerance;
  const bool wind_up =
      ((u_unsat > limit || held_high) && push > 0.0) || ((u_unsat < -limit || held_low) && push < 0.0);
  if (!wind_up) integral_ += e_pitch * params_.fast.period_s;
  const double u = std::clamp(u_unsat, -limit, limit);
  last_output_ = u;
  // `fast` follows the plant meanwhile, so that a hand-over to it continues from what the plant does.
  ControlInput tracked = input;
  tracked.command_voltage = u;
  fast_.track(tracked);
  return ControlOutput{u, std::isfinite(u) ? UpdateStatus::ok : UpdateStatus::fault};
}

}  // namespace aero2::ctl
