// aero2-eval: the paper's evaluation protocol on the simulated plant, headless (docs/evaluation.md).
//
// Exit codes: 0 done, 1 a run faulted or an I/O error, 2 a usage or configuration error.
#include <chrono>
#include <cstdio>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "aero2/cli/cli.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/config/controller_registry.hpp"
#include "aero2/config/system_config.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/report.hpp"

int main(int argc, char** argv) {
  std::string config_path;
  std::string controller = "all";
  std::string out_dir = "results";
  aero2::eval::ReportOptions report;
  aero2::eval::EvaluationOptions options;
  bool quiet = false;

  CLI::App app{
      "Runs the paper's protocol (80-s profile and eight step tests) on the simulated plant and writes\n"
      "summary.json, table.md, a CSV per run and the figures (PNG and SVG) to DIR.",
      "aero2-eval"};
  aero2::cli::configure(app);
  app.add_option("--config", config_path, "System configuration (YAML)")->type_name("FILE")->required();
  app.add_option("--controller", controller, "lqi, mpc, ppo or all (every configured one)")
      ->type_name("NAME")
      ->capture_default_str();
  app.add_option("--out", out_dir, "Output folder (created if needed)")
      ->type_name("DIR")
      ->capture_default_str();
  app.add_flag(
      "--no-csv", [&](std::int64_t) { report.csv = false; }, "Do not write the per-run CSVs");
  app.add_flag(
      "--no-figures", [&](std::int64_t) { report.figures = false; }, "Do not write the figures");
  app.add_option("--threads", options.threads, "Worker threads (0: one per core)")
      ->type_name("N")
      ->check(CLI::Range(0U, 256U).description(""))
      ->capture_default_str();
  app.add_flag("--quiet", quiet, "No progress lines on stderr");
  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;
  if (!quiet) {
    options.progress = [](const aero2::eval::RunProgress& p) {
      std::fprintf(stderr, "aero2-eval: [%2zu/%zu] %s %s %.1f s%s\n", p.done, p.total, p.controller.c_str(),
                   p.run.c_str(), p.wall_s, p.faulted ? " FAULTED" : "");
    };
  }

  try {
    const auto config = aero2::config::load_system_config(config_path);
    // Built once here to fail fast on a bad name or design; every run then builds its own.
    const auto set = aero2::config::build_controller_set(
        config, aero2::config::ControllerChoice::named(controller), aero2::ctl::ExecutionMode::virtual_clock);
    for (const auto& left : set.left_out) {
      std::fprintf(stderr, "aero2-eval: %s not configured in %s, left out of 'all'\n", left.name.c_str(),
                   config_path.c_str());
    }
    const std::vector<std::string>& names = set.names;
    const auto start = std::chrono::steady_clock::now();
    const auto results = aero2::eval::evaluate(config, names, options);
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    aero2::eval::write_report(results, config, out_dir, report);
    std::cout << aero2::eval::table_markdown(results);
    std::printf("\nprotocol wall time %.2f s for %zu controller(s); results in %s\n", wall, names.size(),
                out_dir.c_str());
    int rc = 0;
    for (const auto& r : results) {
      if (r.faulted) {
        std::fprintf(stderr, "aero2-eval: %s faulted: %s\n", r.controller.c_str(), r.fault.c_str());
        rc = 1;
      }
    }
    return rc;
  } catch (const aero2::config::ConfigError& e) {
    std::fprintf(stderr, "aero2-eval: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "aero2-eval: %s\n", e.what());
    return 1;
  }
}
