#include "eval_modes.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "aero2/controllers/ppo_controller.hpp"
#include "aero2/eval/baseline.hpp"
#include "aero2/eval/parallel_runs.hpp"
#include "aero2/eval/profile_runs.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/eval/result_bounds.hpp"
#include "aero2/eval/robustness.hpp"
#include "aero2/system/controller_registry.hpp"

namespace aero2::eval {

namespace {

std::vector<std::string> variant_names() {
  std::vector<std::string> names;
  for (const auto& v : robustness_variants()) names.push_back(v.name);
  return names;
}

std::filesystem::path tolerance_path(const ModeOptions& modes) {
  if (!modes.tolerance.empty()) return modes.tolerance;
  return std::filesystem::path(modes.baseline).parent_path() / "tolerance.json";
}

int gate_summary(const ModeOptions& modes, const std::filesystem::path& summary,
                 const std::vector<std::string>& only, const std::string& out_dir) {
  const Tolerances tolerances(read_json_file(tolerance_path(modes)));
  const auto comparison =
      compare_with_baseline(read_json_file(modes.baseline), read_json_file(summary), tolerances, only);
  const std::string md = baseline_markdown(comparison, modes.baseline);
  std::cout << "\n" << md;
  std::error_code ec;
  std::filesystem::create_directories(out_dir, ec);
  write_text(std::filesystem::path(out_dir) / "baseline.md", md);
  if (!comparison.regression()) return 0;
  for (const auto& d : comparison.deltas) {
    if (d.regression)
      spdlog::error("regression: {} {} (baseline {}, now {}, tolerance {}){}{}", d.controller, d.metric,
                    d.baseline, d.now, d.tolerance, d.note.empty() ? "" : ": ", d.note);
  }
  return 3;
}

}  // namespace

void add_mode_options(CLI::App& app, ModeOptions& modes) {
  app.add_option("--runs-in", modes.runs_in,
                 "thread: all runs in this process; process: a process per run (solvers that are not "
                 "thread-safe side by side); auto: process only when such a solver is selected")
      ->type_name("HOW")
      ->check(CLI::IsMember({"auto", "process", "thread"}).description(""))
      ->capture_default_str();
  app.add_option("--plant-variant", modes.plant_variant,
                 "Perturbed plant: nominal, inertia+20%, inertia-20%, imbalance+0.3, imbalance-0.3, "
                 "noise0.1, deadzone1V")
      ->type_name("NAME")
      ->check(CLI::IsMember(variant_names()).description(""))
      ->capture_default_str();
  app.add_flag("--robustness", modes.robustness,
               "Run on every perturbed plant; writes robustness.md, .csv, .json");
  app.add_option("--baseline", modes.baseline, "Gate on this summary.json: exit 3 on a regression")
      ->type_name("FILE");
  app.add_option("--tolerance", modes.tolerance,
                 "Tolerances for --baseline (default: tolerance.json beside it)")
      ->type_name("FILE");
  app.add_option("--compare", modes.compare, "Gate this stored summary.json instead of running")
      ->type_name("FILE");
  app.add_option("--policy", modes.policies,
                 "Also evaluate PPO policy FILE as controller NAME (repeatable; a researcher's policy beside "
                 "the shipped ones)")
      ->type_name("NAME=FILE");
  app.add_option(
         "--profile", modes.profiles,
         "Run on this reference instead of the protocol: a profile file (.yaml segments, .csv t_s,r_deg) "
         "or a built-in profile's name (paper_80s, paper_steps, step_20, ...); repeatable")
      ->type_name("FILE");
  app.add_option(
         "--references", modes.references,
         "The limits table instead of the protocol: every controller and `preview` on the paper's 80-s "
         "profile and each profile file of DIR, beside its preview and no-preview limits")
      ->type_name("DIR");
  app.add_flag("--reference-variants", modes.reference_variants,
               "With --references: also on inertia ±25 % and imbalance ±0.3 rad/s²");
  // Internal: what the parent starts for each run under --runs-in process.
  app.add_option("--worker", modes.worker, "")->group("");
}

void register_policies(const ModeOptions& modes) {
  for (const auto& spec : modes.policies) {
    const auto eq = spec.find('=');
    const std::string name = spec.substr(0, eq);
    const std::string file = eq == std::string::npos ? "" : spec.substr(eq + 1);
    if (eq == std::string::npos || name.empty() || file.empty())
      throw config::ConfigError("--policy " + spec + ": expected NAME=FILE");
    if (config::find_controller(name))
      throw config::ConfigError("--policy " + spec + ": '" + name + "' is already a controller's name");
    ctl::PpoParams params;
    params.policy_file = file;
    try {
      params.policy = std::make_shared<const ctl::PpoPolicy>(ctl::PpoPolicy::load(file));
    } catch (const std::exception& e) {
      throw config::ConfigError("--policy " + spec + ": " + e.what());
    }
    params.period_s = params.policy->metadata().period_s;  // the rate it was trained at
    ctl::ControllerPlugin plugin;  // no section of its own: the file named on the command line
    plugin.name = name;
    plugin.description = "PPO policy " + file + " (--policy)";
    plugin.make = [params](const ctl::ControllerSettings*,
                           const ctl::LoopFacts&) -> std::unique_ptr<ctl::Controller> {
      return std::make_unique<ctl::PpoController>(params);
    };
    config::register_controller(std::move(plugin));
  }
}

int run_worker(const std::string& config_path, const ModeOptions& modes) {
  try {
    const auto [controller, run] = parse_worker_spec(modes.worker);
    const auto config =
        with_plant_variant(config::load_system_config(config_path), plant_variant(modes.plant_variant));
    const auto result = run_protocol_segment(config, controller, protocol_run_profile(run));
    if (!write_run_record(stdout, result)) {
      spdlog::error("--worker: cannot write the record");
      return 1;
    }
    return 0;
  } catch (const config::ConfigError& e) {
    spdlog::error("--worker: {}", e.what());
    return 2;
  } catch (const std::exception& e) {
    spdlog::error("--worker {}: {}", modes.worker, e.what());
    return 1;
  }
}

namespace {

// What a worker needs to build the same controllers and plant as this process.
std::vector<std::string> worker_arguments(const ModeOptions& modes, const std::string& config_path,
                                          const PlantVariant& variant) {
  std::vector<std::string> args{"--config", config_path, "--plant-variant", variant.name};
  for (const auto& p : modes.policies) {
    args.push_back("--policy");
    args.push_back(p);
  }
  return args;
}

}  // namespace

void use_runs_in(const ModeOptions& modes, const std::string& config_path, const config::SystemConfig& config,
                 const std::vector<std::string>& names, const PlantVariant& variant,
                 EvaluationOptions& options) {
  // auto: threads share one process (no start-up per run) unless a selected controller's solver is serialised
  // process-wide (MPC on MUMPS), whose runs then solve side by side only in separate processes.
  const bool process =
      modes.runs_in == "process" ||
      (modes.runs_in == "auto" && std::any_of(names.begin(), names.end(), [&](const std::string& n) {
         return config::controller_solver_serialised(config, n);
       }));
  if (!process) {
    options.runner = {};
    options.runner_isolates_runs = false;
    return;
  }
  options.runner = process_runner(current_executable(), worker_arguments(modes, config_path, variant));
  options.runner_isolates_runs = true;
}

int run_robustness(const config::SystemConfig& config, const std::string& config_path,
                   const std::vector<std::string>& names, const ModeOptions& modes, EvaluationOptions options,
                   const std::string& out_dir) {
  RobustnessReport report;
  report.nominal = result_bounds(config);
  const auto progress = options.progress;
  for (const auto& variant : robustness_variants()) {
    const auto config_v = with_plant_variant(config, variant);
    use_runs_in(modes, config_path, config_v, names, variant, options);
    if (progress) {
      options.progress = [&](const RunProgress& p) {
        const std::string run = variant.name + ": " + p.run;
        progress(RunProgress{p.controller, run, p.done, p.total, p.wall_s, p.faulted});
      };
    }
    const auto start = std::chrono::steady_clock::now();
    auto results = evaluate(config_v, names, options);
    drop_samples(results);
    spdlog::info("{} done in {:.1f} s", variant.name,
                 std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    report.variants.push_back({variant, result_bounds(config_v), std::move(results)});
  }
  write_robustness(report, out_dir);
  std::cout << robustness_markdown(report);
  std::printf("\nrobustness: %zu plant(s) × %zu controller(s); results in %s/robustness.{md,csv,json}\n",
              report.variants.size(), names.size(), out_dir.c_str());
  return 0;
}

int run_profiles(const config::SystemConfig& config, const std::vector<std::string>& names,
                 const ModeOptions& modes, const EvaluationOptions& options, const ReportOptions& report,
                 const std::string& out_dir) {
  std::vector<ProfileEvaluation> profiles;
  try {
    for (const auto& arg : modes.profiles) {
      ProfileEvaluation p;
      p.profile = resolve_profile(config, arg, &p.source);
      for (const auto& q : profiles) {
        if (q.profile.name() == p.profile.name())
          throw config::ConfigError("--profile " + arg + ": a second profile named '" + p.profile.name() +
                                    "'");
      }
      profiles.push_back(std::move(p));
    }
  } catch (const config::ConfigError& e) {
    spdlog::error("{}", e.what());
    return 2;
  }
  const auto start = std::chrono::steady_clock::now();
  const auto results = evaluate_profiles(config, names, std::move(profiles), options);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  write_profile_report(results, config, out_dir, report);
  std::cout << profiles_markdown(results);
  std::printf("\nprofiles wall time %.2f s for %zu profile(s) x %zu controller(s); results in %s\n", wall,
              results.size(), names.size(), out_dir.c_str());
  int rc = 0;
  for (const auto& p : results) {
    for (const auto& r : p.runs) {
      if (r.faulted) {
        spdlog::error("{} on {} faulted: {}", r.controller, p.profile.name(), r.fault);
        rc = 1;
      }
    }
  }
  return rc;
}

int gate(const ModeOptions& modes, const std::vector<std::string>& only, const std::string& out_dir) {
  return gate_summary(modes, std::filesystem::path(out_dir) / "summary.json", only, out_dir);
}

int compare_only(const ModeOptions& modes, const std::vector<std::string>& only, const std::string& out_dir) {
  if (modes.baseline.empty()) {
    spdlog::error("--compare needs --baseline FILE");
    return 2;
  }
  return gate_summary(modes, modes.compare, only, out_dir);
}

}  // namespace aero2::eval
