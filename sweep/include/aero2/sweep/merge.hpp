// The merge of a sweep: one table of every variant × controller (merged.csv and merged.md) and the figures
// (figures.hpp), from DIR/plan.json and each task's DIR/tasks/task-NNNN/<controller>/summary.json.
//
// Only numbers that are a function of the variant go into the table (no wall or compute times), so the same
// sweep merges to byte-identical files wherever its tasks ran.
//
// Not real-time code.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "aero2/sweep/plan.hpp"

namespace aero2::sweep {

struct Row {
  std::size_t task = 0;
  std::vector<std::string> values;  // one per Plan::keys
  std::string controller;
  std::string status;                   // "ok", "FAULTED" or "missing" (the task has not finished)
  std::string fault;                    // the first fault's cause when FAULTED
  double profile_error_deg = 0.0;       // mean |θ − r| over the 80-s run
  double worst_steady_error_deg = 0.0;  // max |e∞| over the eight steps
  double mean_steady_error_deg = 0.0;   // mean |e∞|
  double mean_overshoot_pct = 0.0;
  double mean_rise_time_s = 0.0;  // negative: a rise never reached
  std::uint64_t fallbacks = 0;
};

struct MergeResult {
  std::vector<Row> rows;  // task-major, controllers in the plan's order
  std::size_t missing = 0;
  std::size_t faulted = 0;
};

// Reads every task's results (std::runtime_error naming the file for a malformed summary).
MergeResult collect(const std::filesystem::path& dir, const Plan& plan);

std::string table_csv(const Plan& plan, const std::vector<Row>& rows);
std::string table_markdown(const Plan& plan, const std::vector<Row>& rows);

// Writes DIR/merged.csv, DIR/merged.md and the figures; returns what it merged.
MergeResult write_merge(const std::filesystem::path& dir);

}  // namespace aero2::sweep
