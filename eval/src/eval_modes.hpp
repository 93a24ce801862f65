// aero2-eval's modes beyond the plain protocol run (the executable's own code, not the library's): the
// worker that runs one run for a parent (parallel_runs.hpp), process or thread runs, a perturbed plant, the
// robustness study (robustness.hpp) and the baseline gate (baseline.hpp). Not real-time code.
#pragma once

#include <string>
#include <vector>

#include "aero2/cli/cli.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/plant_variants.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::eval {

struct ModeOptions {
  std::string runs_in = "auto";  // auto | process | thread
  std::string worker;            // CONTROLLER:RUN: be a worker (internal)
  std::string plant_variant = "nominal";
  bool robustness = false;
  std::string baseline;               // summary.json to gate on
  std::string tolerance;              // its tolerance file (default: tolerance.json beside the baseline)
  std::string compare;                // a stored summary.json to gate instead of running
  std::vector<std::string> policies;  // --policy NAME=FILE: more PPO policies, evaluated as controller NAME
  std::vector<std::string> profiles;  // --profile FILE|NAME: run these references instead of the protocol
  std::string references;             // --references DIR: the limits table (reference_table.hpp)
  bool reference_variants = false;  // --reference-variants: that table also on inertia ±25 %, imbalance ±0.3
};

// Registers each --policy NAME=FILE as a PPO controller NAME (the registry, docs/controllers.md), so that it
// is one more column of the table and figures. Throws ConfigError naming the option for a bad spec, a name
// that is taken or a policy file that does not load. Relative files are taken from the working directory.
void register_policies(const ModeOptions& modes);

void add_mode_options(CLI::App& app, ModeOptions& modes);

// --worker: one run, its record on stdout. Exit 0, or 2 on a configuration error, 1 otherwise.
int run_worker(const std::string& config_path, const ModeOptions& modes);

// Sets options.runner for --runs-in (process: a worker per run of this executable on config_path and the
// variant; auto: process only when one of `names` has a serialised solver under `config`).
void use_runs_in(const ModeOptions& modes, const std::string& config_path, const config::SystemConfig& config,
                 const std::vector<std::string>& names, const PlantVariant& variant,
                 EvaluationOptions& options);

// --robustness: the protocol on every plant variant, the table on stdout and robustness.{md,csv,json} in
// out_dir. Exit 0 (a fault on a perturbed plant is a result, marked in the table), 1 on an error.
int run_robustness(const config::SystemConfig& config, const std::string& config_path,
                   const std::vector<std::string>& names, const ModeOptions& modes, EvaluationOptions options,
                   const std::string& out_dir);

// --references DIR: every controller (and `preview`) on the paper's 80-s profile and every profile file of
// DIR, beside each reference's preview and no-preview limits (reference_table.hpp); the table on stdout and
// references.md / references.json in out_dir. Exit 0, 1 when a run faulted, 2 for a bad profile file.
int run_references(const config::SystemConfig& config, const std::vector<std::string>& names,
                   const ModeOptions& modes, const std::string& out_dir);

// --profile: every controller on every profile (profile_runs.hpp), the table on stdout and profiles.json,
// profiles.md, the CSVs and figures in out_dir. Exit 0, 1 when a run faulted, 2 for a bad profile file.
int run_profiles(const config::SystemConfig& config, const std::vector<std::string>& names,
                 const ModeOptions& modes, const EvaluationOptions& options, const ReportOptions& report,
                 const std::string& out_dir);

// --baseline after a run: compares out_dir/summary.json, prints the table, writes out_dir/baseline.md.
// Returns 0, or 3 on a regression. `only`: the controllers asked for (empty: all of the baseline's).
int gate(const ModeOptions& modes, const std::vector<std::string>& only, const std::string& out_dir);
// --compare SUMMARY --baseline FILE: the same gate on a stored summary, without running.
int compare_only(const ModeOptions& modes, const std::vector<std::string>& only, const std::string& out_dir);

}  // namespace aero2::eval
