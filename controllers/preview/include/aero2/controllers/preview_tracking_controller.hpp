// Preview tracking ("preview"): follows the preview-optimal trajectory of a reference known in advance, and
// behaves as `fast` when none is known (docs/preview.md).
//
// When the loop is about to play a known reference (reference_preview.hpp), set_preview() plans, before
// activation, the least-∫|r − θ| trajectory (θ*, ω*, u*) on the design model at voltage_fraction of the
// voltage limit (ctl::plan_preview, direct transcription on Ipopt): the remaining voltage is the feedback's
// headroom for model error. Each update (2 ms) then applies
//
//   u = u*(t) − d̂/b + k_θ·(θ*(t) − θ) + k_ω·(ω*(t) − ω̂) − k_i·∫(θ − θ*) dt
//
// with θ*, ω*, u* interpolated linearly between the plan's nodes, the gains of `fast` (the paper's LQI
// weights), ω̂ and d̂ from the [θ, ω, d] observer (d̂ takes imbalance and model error), and the integrator held
// while the output saturates or the safety filter holds it back. Outside the plan — no preview, after its
// end, or a reference that leaves the previewed one (a set-point by hand) — the embedded `fast` controller
// runs; it tracks the plant while the plan runs, so the hand-over is bumpless.
//
// Construction and set_preview() are not real-time safe (the plan is an Ipopt solve of seconds); reset(),
// update() and track() are (array look-ups and fixed arithmetic; the embedded `fast` is real-time safe).
#pragma once

#include <Eigen/Dense>
#include <cstdint>
#include <limits>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/fast_tracking_controller.hpp"
#include "aero2/controllers/reference_preview.hpp"

namespace aero2::ctl {

struct PreviewTrackingParams {
  FastTrackingParams fast;         // the fallback, and the feedback's model, period, Q, R and observer
  double voltage_fraction = 0.93;  // the plan's |u| bound as a fraction of the voltage limit
  double plan_step_s = 0.01;       // the plan's collocation step (docs/limit.md: why 10 ms)
  // How far the loop's reference may leave the previewed one (beyond the span of the two neighbouring
  // samples) before the plan is given up for the rest of the run.
  double reference_tolerance_rad = 1e-3;
  // Whether the observer's d̂ enters as −d̂/b (on top of the integrator).
  bool disturbance_feedforward = true;
};

class PreviewTrackingController final : public Controller, public PreviewConsumer {
 public:
  explicit PreviewTrackingController(const PreviewTrackingParams& params);

  std::string_view name() const noexcept override { return "preview"; }
  double period_s() const noexcept override { return params_.fast.period_s; }
  void set_preview(const ReferencePreview& preview) override;
  void reset(const ControlInput& input) noexcept override;
  ControlOutput update(const ControlInput& input) noexcept override;
  void track(const ControlInput& input) noexcept override;
  // Onto a plan the first update applies the plan's voltage, not the one applied before; without a plan it
  // is `fast`, which is bumpless.
  bool bumpless() const noexcept override { return plan_pitch_.empty(); }

  // For tests and the evaluation.
  bool has_plan() const noexcept { return !plan_pitch_.empty(); }
  bool following_plan() const noexcept { return following_; }
  double plan_mean_abs_error_rad() const noexcept { return plan_error_rad_; }
  double plan_solve_s() const noexcept { return plan_solve_s_; }

 private:
  struct Sample {
    double pitch = 0.0;
    double rate = 0.0;
    double voltage = 0.0;
  };
  // Whether the plan covers loop time t with a reference the plan was made for; fills the plan's sample.
  bool on_plan(double t, double reference, Sample& out) const noexcept;
  double estimate(double pitch, double applied_voltage) noexcept;  // observer step; returns ω̂

  PreviewTrackingParams params_;
  FastTrackingController fast_;
  Eigen::RowVector3d k_;  // fast's gains: u_fb = k_θ·e_θ + k_ω·e_ω − k_i·∫e (its convention)
  Eigen::Vector3d observer_gain_;
  Eigen::Vector3d x_hat_ = Eigen::Vector3d::Zero();  // [θ, ω, d]

  // The plan (set before activation, read-only on the RT thread).
  double plan_start_s_ = 0.0;
  double plan_step_s_ = 0.0;
  std::vector<double> plan_reference_;
  std::vector<double> plan_pitch_;
  std::vector<double> plan_rate_;
  std::vector<double> plan_voltage_;
  double plan_error_rad_ = 0.0;
  double plan_solve_s_ = 0.0;

  bool following_ = false;  // the last update followed the plan
  bool abandoned_ = false;  // the reference left the plan in this run: `fast` for the rest of it
  bool first_update_ = true;
  double integral_ = 0.0;  // ∫(θ − θ*) dt
  double last_output_ = std::numeric_limits<double>::quiet_NaN();
};

}  // namespace aero2::ctl
