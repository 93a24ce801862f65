// The regression gate (aero2-eval --baseline FILE [--tolerance FILE], docs/evaluation.md "Baseline gate"):
// compares a run's summary.json with a stored one, metric by metric, against per-metric tolerances, and
// renders what moved as a markdown table fit for a merge-request comment.
//
// Only the simulated results are compared: tracking metrics, fallbacks and faults. Compute and wall times
// depend on the machine and its load and are not gated.
//
// Not real-time safe.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace aero2::eval {

// One compared number. "worse" is in the metric's bad direction (larger error, overshoot, rise time,
// voltage std, fallbacks; a fault; a missing controller).
struct MetricDelta {
  std::string controller;
  std::string metric;  // e.g. "profile.mean_abs_error_deg", "steps.+20.overshoot_pct"
  double baseline = 0.0;
  double now = 0.0;
  double tolerance = 0.0;
  bool regression = false;   // worse by more than the tolerance
  bool improvement = false;  // better by more than the tolerance (the baseline is stale)
  std::string note;          // "missing", "fault", "rise never reached"
};

struct BaselineComparison {
  std::vector<MetricDelta> deltas;  // every compared metric
  bool regression() const;
  std::size_t compared() const { return deltas.size(); }
};

// The tolerance file: {"default": T, "metrics": {"profile.mean_abs_error_deg": T, "steps.overshoot_pct": T,
// …}} with T = {"abs": a, "rel": r}: a change is within tolerance when |now − baseline| ≤ a + r·|baseline|.
// Step metrics are looked up without their target ("steps.overshoot_pct"). Throws std::runtime_error naming
// the key on a malformed file.
struct ToleranceSpec {
  double abs = 0.0;
  double rel = 0.0;
};
class Tolerances {
 public:
  explicit Tolerances(const nlohmann::json& file);
  ToleranceSpec of(const std::string& metric) const;
  double allowed(const std::string& metric, double baseline) const;

 private:
  ToleranceSpec default_;
  std::vector<std::pair<std::string, ToleranceSpec>> metrics_;
};

// Compares the controllers `only` (empty: every controller of the baseline) of `now` with `baseline`. A
// controller of the baseline that is not in `now` is a regression ("missing"); one in `now` only is ignored.
BaselineComparison compare_with_baseline(const nlohmann::json& baseline, const nlohmann::json& now,
                                         const Tolerances& tolerances,
                                         const std::vector<std::string>& only = {});

// The markdown report: a verdict line, then the table of what moved (metric, baseline, now, Δ, tolerance)
// — regressions first, then improvements beyond tolerance, then changes within tolerance.
std::string baseline_markdown(const BaselineComparison& c, const std::string& baseline_name);

// Reads a JSON file; throws std::runtime_error naming the file.
nlohmann::json read_json_file(const std::filesystem::path& file);

}  // namespace aero2::eval
