// aero2-eval --references DIR (eval_modes.hpp): the limits table of issue 29 (reference_table.hpp).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <nlohmann/json.hpp>

#include "aero2/eval/reference_table.hpp"
#include "aero2/system/profile_file.hpp"
#include "eval_modes.hpp"

namespace aero2::eval {

namespace {

nlohmann::json nan_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr);
}

nlohmann::json references_json(const std::vector<ReferenceRow>& rows) {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& row : rows) {
    nlohmann::json j{{"reference", row.reference},
                     {"variant", row.variant},
                     {"preview_limit_deg", row.preview_limit_deg},
                     {"no_preview_limit_deg", nan_null(row.no_preview_limit_deg)},
                     {"preview_converged", row.preview_converged},
                     {"preview_solve_cpu_s", row.preview_solve_cpu_s}};
    nlohmann::json results = nlohmann::json::array();
    for (const auto& c : row.results) {
      results.push_back({{"controller", c.controller},
                         {"mean_abs_error_deg", c.mean_abs_error_deg},
                         {"preview_limit_ratio", c.mean_abs_error_deg / row.preview_limit_deg},
                         {"overshoot_pct", nan_null(c.overshoot_pct)},
                         {"steady_error_deg", nan_null(c.steady_error_deg)},
                         {"update_p99_us", c.update_p99_us},
                         {"faulted", c.faulted},
                         {"fault", c.fault}});
    }
    j["results"] = std::move(results);
    list.push_back(std::move(j));
  }
  return list;
}

}  // namespace

int run_references(const config::SystemConfig& config, const std::vector<std::string>& names,
                   const ModeOptions& modes, const std::string& out_dir) {
  std::vector<ReferenceCase> references{{"profile80", rt::ReferenceProfile::paper_80s()}};
  try {
    for (auto& p : config::load_profile_folder(modes.references, config::profile_bounds(config))) {
      references.push_back({p.name(), std::move(p)});
    }
  } catch (const config::ConfigError& e) {
    spdlog::error("{}", e.what());
    return 2;
  }
  std::vector<std::string> controllers = names;
  if (std::find(controllers.begin(), controllers.end(), "preview") == controllers.end()) {
    controllers.emplace_back("preview");
  }
  std::vector<PlantVariant> variants = reference_table_variants();
  if (!modes.reference_variants) variants.resize(1);
  ReferenceTableOptions options;
  options.progress = [](const std::string& line) { spdlog::info("{}", line); };
  const auto start = std::chrono::steady_clock::now();
  const auto rows = reference_table(config, controllers, references, variants, options);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const std::string md = reference_table_markdown(rows);
  std::filesystem::create_directories(out_dir);
  std::ofstream(std::filesystem::path(out_dir) / "references.md") << md;
  std::ofstream(std::filesystem::path(out_dir) / "references.json") << references_json(rows).dump(2) << "\n";
  std::cout << md;
  std::printf(
      "\nreferences wall time %.1f s for %zu reference(s) x %zu controller(s) x %zu plant(s); in %s\n", wall,
      references.size(), controllers.size(), variants.size(), out_dir.c_str());
  int rc = 0;
  for (const auto& row : rows) {
    for (const auto& c : row.results) {
      if (c.faulted && row.variant == "nominal") {
        spdlog::error("{} on {} faulted: {}", c.controller, row.reference, c.fault);
        rc = 1;
      }
    }
  }
  return rc;
}

}  // namespace aero2::eval
