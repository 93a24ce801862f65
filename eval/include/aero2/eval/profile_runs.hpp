// Runs on any reference profile (aero2-eval --profile, aero2-sweep's `profiles:`, the Python evaluate()):
// every controller on every profile, each run from rest at 0° with a fresh plant and controller, exactly as
// the protocol's runs (run_protocol_segment). Reported like the built-in ones: mean |θ − r| over the run, and
// for a piecewise-constant profile the step metrics of every set-point change and the no-preview limit
// (docs/evaluation.md, "Runs on any profile").
//
// Not real-time safe (allocates, threads); evaluation only.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/rt/reference_profile.hpp"

namespace aero2::eval {

struct ProfileRun {
  std::string controller;
  rt::VirtualRunResult result;
  double mean_abs_error_deg = 0.0;  // mean |θ − r| over every base tick, measured pitch (as profile80)
  // Piecewise-constant profiles: one per set-point change (rt::ReferenceProfile::set_point_changes()), the
  // change's from/to as target and y relative to the old set point; settling window min(5 s, hold / 3).
  std::vector<StepMetrics> steps;
  double mean_abs_steady_state_error_deg = 0.0;  // over the changes (0 without)
  double max_overshoot_pct = 0.0;
  double mean_rise_time_s = 0.0;  // NaN when a rise was never reached
  Percentiles compute_us;
  bool faulted = false;
  std::string fault;
  double wall_s = 0.0;
};

struct ProfileEvaluation {
  rt::ReferenceProfile profile;
  std::string source;  // the file it came from, or "built-in"
  // The no-preview limit of mean |θ − r| (tracking_limit.hpp) for a piecewise-constant profile; NaN when it
  // is not defined (a continuous profile) or cannot be computed (limit_note says why).
  double limit_mean_abs_error_deg = 0.0;
  std::string limit_note;
  std::vector<ProfileRun> runs;  // one per controller, in the order asked
};

// A --profile argument: a built-in profile's name (rt::paper_profiles(): paper_80s, paper_steps, step_5, …)
// or a profile file (config::load_profile_file, bounded by config::profile_bounds(config)). Throws
// config::ConfigError naming the file and line.
rt::ReferenceProfile resolve_profile(const config::SystemConfig& config, const std::string& name_or_file,
                                     std::string* source = nullptr);

// Runs every controller on every profile (runs spread over options.threads; a controller whose solver is
// serialised process-wide runs its profiles one after another on one thread). options.runner is not used:
// these runs are in this process.
std::vector<ProfileEvaluation> evaluate_profiles(const config::SystemConfig& config,
                                                 const std::vector<ControllerSource>& controllers,
                                                 std::vector<ProfileEvaluation> profiles,
                                                 const EvaluationOptions& options = {});
// The same for configured controller names.
std::vector<ProfileEvaluation> evaluate_profiles(const config::SystemConfig& config,
                                                 const std::vector<std::string>& names,
                                                 std::vector<ProfileEvaluation> profiles,
                                                 const EvaluationOptions& options = {});

// profiles.json, profiles.md, `<controller>_<profile>.csv` per run and `profile_<profile>.png/.svg` per
// profile in dir. Throws std::runtime_error naming the file on failure.
std::string profiles_json(const std::vector<ProfileEvaluation>& results, const config::SystemConfig& config);
std::string profiles_markdown(const std::vector<ProfileEvaluation>& results);
void write_profile_report(const std::vector<ProfileEvaluation>& results, const config::SystemConfig& config,
                          const std::filesystem::path& dir, const ReportOptions& options = {});

}  // namespace aero2::eval
