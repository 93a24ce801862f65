// aero2-eval: the paper's evaluation protocol on the simulated plant, headless.
//
//   aero2-eval --config FILE --controller NAME|all --out DIR [--no-csv] [--no-figures] [--threads N]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/config/system_config.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/report.hpp"

namespace {

void usage(std::FILE* to) {
  std::fprintf(
      to,
      "usage: aero2-eval --config FILE --controller NAME|all --out DIR [--no-csv] [--no-figures] "
      "[--threads N]\n"
      "Runs the paper's protocol (80-s profile and eight step tests) on the simulated plant and writes\n"
      "summary.json, table.md, a CSV per run and PNG figures to DIR.\n");
}

}  // namespace

int main(int argc, char** argv) {
  std::string config_path;
  std::string controller = "all";
  std::string out_dir = "results";
  aero2::eval::ReportOptions report;
  aero2::eval::EvaluationOptions options;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "aero2-eval: %s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--config") {
      config_path = value();
    } else if (arg == "--controller") {
      controller = value();
    } else if (arg == "--out") {
      out_dir = value();
    } else if (arg == "--no-csv") {
      report.csv = false;
    } else if (arg == "--no-figures") {
      report.figures = false;
    } else if (arg == "--threads") {
      try {
        options.threads = static_cast<unsigned>(std::stoul(value()));
      } catch (const std::exception&) {
        std::fprintf(stderr, "aero2-eval: --threads takes a whole number\n");
        return 2;
      }
    } else if (arg == "-h" || arg == "--help") {
      usage(stdout);
      return 0;
    } else {
      std::fprintf(stderr, "aero2-eval: unknown argument '%s'\n", arg.c_str());
      usage(stderr);
      return 2;
    }
  }
  if (config_path.empty()) {
    usage(stderr);
    return 2;
  }
  try {
    const auto config = aero2::config::load_system_config(config_path);
    std::vector<std::string> names;
    if (controller == "all") {
      for (const auto& n : aero2::config::controller_names()) {
        if (aero2::config::controller_configured(config, n)) {
          names.push_back(n);
        } else {
          std::fprintf(stderr, "aero2-eval: %s not configured in %s, left out of 'all'\n", n.c_str(),
                       config_path.c_str());
        }
      }
    } else {
      names.push_back(controller);
    }
    for (const auto& n : names) (void)aero2::config::make_controller(config, n);  // fail fast on a bad name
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
