// The 2-DOF step protocol on the simulated 2-DOF plant (docs/two-dof.md), headless under a virtual clock:
// pitch steps with the yaw reference held at 0 and yaw steps with the pitch reference held at 0, each from
// rest at 0 with a fresh plant and controller, 10 s at 0 then 60 s at the target (the 1-DOF step runs'
// timing, docs/evaluation.md). Per run: the stepped axis' e∞, Mp, t_r (eval::step_metrics, the 1-DOF
// definitions) and mean |error|, and the held axis' cross-coupling excursion (max |held − 0| after the step).
//
// Until the loop core carries two axes (issue 27's next part) the run is its own fixed-period loop here:
// read both encoders, update the controller, hold its voltages for one period. Not real-time code.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "aero2/controllers/two_dof_lqi.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/sim/two_dof_plant.hpp"

namespace aero2::eval {

enum class TwoDofAxis : std::uint8_t { pitch, yaw };

struct TwoDofStep {
  TwoDofAxis axis = TwoDofAxis::pitch;
  double target_deg = 0.0;
  std::string name() const;  // "pitch_+20", "yaw_-90"
};

// Pitch ±5°, ±10°, ±20°; yaw ±30°, ±60°, ±90°.
std::vector<TwoDofStep> two_dof_protocol_steps();

struct TwoDofTiming {
  double period_s = 0.002;  // the LQI's period, as in 1-DOF
  double hold_s = 10.0;     // at 0 before the step
  double step_s = 60.0;     // at the target
  double settle_window_s = 5.0;
};

struct TwoDofStepResult {
  TwoDofStep step;
  StepMetrics stepped;                   // the stepped axis, in degrees, on the measured (quantised) angle
  double mean_abs_error_deg = 0.0;       // the stepped axis, over the whole run
  double held_excursion_deg = 0.0;       // the held axis: max |angle − 0| after the step
  double held_excursion_true_deg = 0.0;  // the same on the plant's true (unquantised) angle
  double held_final_deg = 0.0;           // the held axis' mean over the settling window
  double max_abs_voltage = 0.0;          // either motor, over the run
  bool finite = true;                    // every output was finite
};

struct TwoDofProtocolResult {
  std::vector<TwoDofStepResult> steps;
  // Per stepped axis: mean Mp, max |e∞|, mean t_r, mean of the runs' mean |error|, max held excursion
  // (measured and true).
  struct Axis {
    double mean_overshoot_pct = 0.0;
    double max_abs_steady_state_error_deg = 0.0;
    double mean_rise_time_s = 0.0;
    double mean_abs_error_deg = 0.0;
    double max_held_excursion_deg = 0.0;
    double max_held_excursion_true_deg = 0.0;
  };
  Axis pitch;  // over the pitch steps (the held axis is yaw)
  Axis yaw;    // over the yaw steps (the held axis is pitch)
};

TwoDofStepResult run_two_dof_lqi_step(const sim::TwoDofPlantParams& plant, const ctl::TwoDofLqiParams& lqi,
                                      const TwoDofStep& step, const TwoDofTiming& timing = {});
TwoDofProtocolResult run_two_dof_lqi_protocol(const sim::TwoDofPlantParams& plant,
                                              const ctl::TwoDofLqiParams& lqi,
                                              const TwoDofTiming& timing = {});

// The per-run table and the per-axis summary, as Markdown.
std::string two_dof_table_markdown(const TwoDofProtocolResult& result);

}  // namespace aero2::eval
