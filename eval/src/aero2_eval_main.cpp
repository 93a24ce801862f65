// aero2-eval: the paper's evaluation protocol on the simulated plant, headless (docs/evaluation.md).
//
// Exit codes: 0 done, 1 a run faulted or an I/O error, 2 a usage or configuration error, 3 a regression
// against --baseline beyond its tolerances.
#include <chrono>
#include <cstdio>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "aero2/base/log.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/config/program_exit.hpp"
#include "aero2/eval/baseline.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/parallel_runs.hpp"
#include "aero2/eval/plant_variants.hpp"
#include "aero2/eval/report.hpp"
#include "aero2/eval/result_bounds.hpp"
#include "aero2/eval/robustness.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"
#include "eval_modes.hpp"

int main(int argc, char** argv) {
  aero2::log::init("aero2-eval");
  std::string log_level;
  std::string config_path;
  std::string controller = "all";
  std::string out_dir = "results";
  aero2::eval::ReportOptions report;
  aero2::eval::EvaluationOptions options;
  bool quiet = false;
  aero2::eval::ModeOptions modes;

  CLI::App app{
      "Runs the paper's protocol (80-s profile and eight step tests) on the simulated plant and writes\n"
      "summary.json, table.md, a CSV per run and the figures (PNG and SVG) to DIR.",
      "aero2-eval"};
  aero2::cli::configure(app);
  app.footer(
      "Exit codes: 0 done, 1 a run faulted or an I/O error, 2 usage or configuration, 3 a regression "
      "against\n"
      "--baseline beyond its tolerances.");
  app.add_option("--config", config_path, "System configuration (YAML)")->type_name("FILE")->required();
  // The names are the registry's (--list): this text does not change when a controller is added.
  app.add_option("--controller", controller,
                 "A registered controller (--list), or all (every configured one)")
      ->type_name("NAME")
      ->capture_default_str();
  bool list = false;
  app.add_flag("--list", list,
               "Print the registered controllers, whether --config configures each, and their descriptions");
  app.add_option("--out", out_dir, "Output folder (created if needed)")
      ->type_name("DIR")
      ->capture_default_str();
  app.add_flag(
      "--no-csv", [&](std::int64_t) { report.csv = false; }, "Do not write the per-run CSVs");
  app.add_flag(
      "--no-figures", [&](std::int64_t) { report.figures = false; }, "Do not write the figures");
  app.add_option("--threads", options.threads, "Runs at a time (0: one per core)")
      ->type_name("N")
      ->check(CLI::Range(0U, 256U).description(""))
      ->capture_default_str();
  app.add_flag("--quiet", quiet, "No progress lines (the log's info entries)");
  aero2::eval::add_mode_options(app, modes);
  aero2::cli::add_log_level(app, log_level);
  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;
  aero2::log::set_level(aero2::log::pick_level(log_level, "info"));
  if (const int rc = aero2::config::run_program([&] {
        aero2::eval::register_policies(modes);
        return 0;
      }))
    return rc;
  if (!modes.worker.empty()) return aero2::eval::run_worker(config_path, modes);
  if (!quiet) {
    options.progress = [](const aero2::eval::RunProgress& p) {
      spdlog::info("[{:2}/{}] {} {} {:.1f} s{}", p.done, p.total, p.controller, p.run, p.wall_s,
                   p.faulted ? " FAULTED" : "");
    };
  }

  return aero2::config::run_program([&] {
    const auto config = aero2::config::load_system_config(config_path);
    aero2::log::set_level(aero2::log::pick_level(log_level, config.log_level));
    if (list) {
      for (const auto& p : aero2::config::registered_controllers()) {
        const char* state = p.experiment                                            ? "experiment"
                            : !aero2::config::controller_configured(config, p.name) ? "not configured"
                            : p.opt_in ? "by name only"  // left out of "all" (plugin.hpp)
                                       : "configured";
        std::printf("%-10s %-15s %s\n", p.name.c_str(), state, p.description.c_str());
      }
      return 0;
    }
    std::vector<std::string> names;
    {
      // Built once here to fail fast on a bad name or design (and destroyed at once); every run then builds
      // its own.
      const auto set =
          aero2::config::build_controller_set(config, aero2::config::ControllerChoice::named(controller),
                                              aero2::ctl::ExecutionMode::virtual_clock);
      for (const auto& left : set.left_out)
        spdlog::info("{} not configured in {}, left out of 'all'", left.name, config_path);
      names = set.names;
    }
    const std::vector<std::string> selected =
        controller == "all" ? std::vector<std::string>{} : std::vector<std::string>{controller};
    if (!modes.compare.empty()) return aero2::eval::compare_only(modes, selected, out_dir);
    if (modes.robustness)
      return aero2::eval::run_robustness(config, config_path, names, modes, options, out_dir);
    const auto& variant = aero2::eval::plant_variant(modes.plant_variant);
    const auto config_run = aero2::eval::with_plant_variant(config, variant);
    if (!modes.references.empty()) return aero2::eval::run_references(config_run, names, modes, out_dir);
    if (!modes.profiles.empty())
      return aero2::eval::run_profiles(config_run, names, modes, options, report, out_dir);
    aero2::eval::use_runs_in(modes, config_path, config_run, names, variant, options);
    const auto start = std::chrono::steady_clock::now();
    const auto results = aero2::eval::evaluate(config_run, names, options);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    aero2::eval::write_report(results, config_run, out_dir, report);
    std::cout << aero2::eval::table_markdown(results, aero2::eval::result_bounds(config_run));
    std::printf("\nprotocol wall time %.2f s for %zu controller(s); results in %s\n", wall, names.size(),
                out_dir.c_str());
    int rc = modes.baseline.empty() ? 0 : aero2::eval::gate(modes, selected, out_dir);
    for (const auto& r : results) {
      if (r.faulted) {
        spdlog::error("{} faulted: {}", r.controller, r.fault);
        rc = rc == 0 ? 1 : rc;
      }
    }
    return rc;
  });
}
