// Every controller on every reference, beside that reference's physical limits (issue 29's table;
// aero2-eval --references DIR, docs/results.md): mean |r − θ| of each controller, the preview limit
// (preview_limit.hpp) and, for step profiles, today's no-preview limit (tracking_limit.hpp), the ratios, and
// for step profiles the worst overshoot and steady-state error; optionally on perturbed plants.
//
// Each run is a fresh plant and a fresh controller on the loop core under the virtual clock, as the paper's
// protocol (evaluation.hpp: run_protocol_segment, which hands a controller that plans ahead the whole
// reference). Runs are spread over threads. Not real-time code.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "aero2/eval/plant_variants.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::eval {

struct ReferenceCase {
  std::string name;  // the file's stem, or "profile80"
  rt::ReferenceProfile profile;
};

struct ControllerOnReference {
  std::string controller;
  double mean_abs_error_deg = 0.0;  // measured pitch against r, every tick, as the paper's 80-s metric
  // Step profiles only (NaN otherwise): the largest overshoot past a new set-point as % of that step (steps
  // of 2° and more: smaller ones are a few encoder counts), and the largest |r − θ| averaged over the last
  // second of a hold that ends 1 s before the next change (a controller with preview leaves a hold early).
  double overshoot_pct = 0.0;
  double steady_error_deg = 0.0;
  double update_p99_us = 0.0;  // the controller's compute per update, this run
  bool faulted = false;
  std::string fault;
};

struct ReferenceRow {
  std::string reference;
  std::string variant;                // "nominal", "inertia+25%", …
  double preview_limit_deg = 0.0;     // preview_limit's replayed optimum on this row's plant
  double no_preview_limit_deg = 0.0;  // tracking_limit; NaN for a reference that is not piecewise constant
  double preview_solve_cpu_s = 0.0;   // the limit's solve, CPU
  bool preview_converged = false;
  std::vector<ControllerOnReference> results;  // in the order asked
};

struct ReferenceTableOptions {
  unsigned threads = 0;                              // 0: one per core
  std::function<void(const std::string&)> progress;  // one line per finished item; empty: quiet
};

// The table's perturbed plants: inertia ±25 % and imbalance ±0.3 rad/s² (issue 29).
std::vector<PlantVariant> reference_table_variants();

// Rows in the order: each variant (nominal first), each reference.
std::vector<ReferenceRow> reference_table(const config::SystemConfig& config,
                                          const std::vector<std::string>& controllers,
                                          const std::vector<ReferenceCase>& references,
                                          const std::vector<PlantVariant>& variants,
                                          const ReferenceTableOptions& options = {});

// The table as Markdown: per variant, one row per reference with the limits, each controller's mean |e| and
// its ratio to the preview limit; the best controller's ratio and whether it meets issue 29's goal.
std::string reference_table_markdown(const std::vector<ReferenceRow>& rows);

// The worst overshoot [% of the step] and steady-state error [deg] of a run on a piecewise-constant profile
// (pitch and reference in rad, every tick at `period_s`).
struct StepQuality {
  double overshoot_pct = 0.0;
  double steady_error_deg = 0.0;
};
StepQuality step_quality(const rt::ReferenceProfile& profile, const std::vector<double>& time_s,
                         const std::vector<double>& pitch_rad);

}  // namespace aero2::eval
