// Writes the evaluation's results: summary.json, a CSV per run, table.md in the layout of the paper's Table I
// with the paper's bench numbers beside ours, and the figures (PNG + SVG, plot.hpp).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/result_bounds.hpp"

namespace aero2::eval {

struct ReportOptions {
  bool csv = true;
  bool figures = true;
};

// The paper's Table I (real bench), for the comparison columns. Indexed like rt::paper_step_targets_deg().
struct PaperColumn {
  std::vector<double> steady_state_error_deg;
  std::vector<double> overshoot_pct;
  std::vector<double> rise_time_s;
  double mean_abs_profile_error_deg = 0.0;
  const char* effort = "";
  // Why this controller's simulated overshoot may differ from the bench's: printed under the table when the
  // mean Mp differs by more than kOvershootNoteGapPct points.
  const char* overshoot_note = "";
};
inline constexpr double kOvershootNoteGapPct = 2.0;
// nullptr when the paper has no column for that controller name.
const PaperColumn* paper_column(const std::string& controller);

// Every result beside the physical limit (result_bounds.hpp) as "× of the limit"; the overloads without
// bounds compute them from the configuration (summary_json) or show none (table_markdown).
std::string summary_json(const std::vector<ControllerEvaluation>& results,
                         const config::SystemConfig& config);
std::string summary_json(const std::vector<ControllerEvaluation>& results, const config::SystemConfig& config,
                         const ResultBounds& bounds);
std::string table_markdown(const std::vector<ControllerEvaluation>& results);
std::string table_markdown(const std::vector<ControllerEvaluation>& results, const ResultBounds& bounds);

// summary.json's number: NaN (a rise never reached, no limit) is written as −1.
double json_number(double v);
// One run's CSV (t_s, reference_deg, pitch_measured_deg, pitch_true_deg, voltage_v at every base tick), as
// write_report writes it. Throws std::runtime_error naming the file on failure.
void write_run_csv(const std::filesystem::path& path, const rt::VirtualRunResult& run);
// Writes a whole text file. Throws std::runtime_error naming the file on failure.
void write_text(const std::filesystem::path& path, const std::string& text);

// Writes everything to dir (created if needed). Throws std::runtime_error naming the file on I/O failure.
void write_report(const std::vector<ControllerEvaluation>& results, const config::SystemConfig& config,
                  const std::filesystem::path& dir, const ReportOptions& options = {});

}  // namespace aero2::eval
