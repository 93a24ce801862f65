// The merge of a sweep: one table of every variant × controller (merged.csv and merged.md) and the figures
// (figures.hpp), from DIR/plan.json and each task's DIR/tasks/task-NNNN/<controller>/summary.json (and, in a
// training sweep, the task's status.json and train.json: the training's outcome and final numbers).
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
  std::string status;  // "ok", "FAULTED", "FAILED" (a training sweep's training ended with an error) or
                       // "missing" (the task has not finished)
  std::string fault;   // the first fault's cause when FAULTED, the trainer's error when FAILED
  double profile_error_deg = 0.0;       // mean |θ − r| over the 80-s run
  double worst_steady_error_deg = 0.0;  // max |e∞| over the eight steps
  double mean_steady_error_deg = 0.0;   // mean |e∞|
  double mean_overshoot_pct = 0.0;
  double mean_rise_time_s = 0.0;  // negative: a rise never reached
  std::uint64_t fallbacks = 0;
  // mean |θ − r| on each of the plan's profiles (its profiles.json), in the plan's order; NaN: the run
  // faulted.
  std::vector<double> profile_errors_deg;
  // A training sweep's training (its train.json): the steps trained, SB3's ep_rew_mean at the end (NaN before
  // an episode ended) and the mean |θ − r| of the last deterministic 80-s episode of the training's curve.
  std::uint64_t train_steps = 0;
  double train_final_reward = 0.0;
  double train_final_abs_error_deg = 0.0;
};

struct MergeResult {
  std::vector<Row> rows;  // task-major, controllers in the plan's order
  std::size_t missing = 0;
  std::size_t faulted = 0;
  std::size_t failed = 0;  // trainings that ended with an error
};

// Reads every task's results (std::runtime_error naming the file for a malformed summary).
MergeResult collect(const std::filesystem::path& dir, const Plan& plan);

std::string table_csv(const Plan& plan, const std::vector<Row>& rows);
std::string table_markdown(const Plan& plan, const std::vector<Row>& rows);

// Writes DIR/merged.csv, DIR/merged.md and the figures; returns what it merged.
MergeResult write_merge(const std::filesystem::path& dir);

}  // namespace aero2::sweep
