// The robustness study (aero2-eval --robustness, docs/results.md "Robustness"): the whole protocol for every
// controller on each perturbed plant of plant_variants.hpp, reported in one table (markdown, CSV, JSON). A
// controller that faults on a plant is marked "fault (cause)" in its row, its numbers kept but not hidden.
//
// Not real-time safe.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/plant_variants.hpp"
#include "aero2/eval/result_bounds.hpp"

namespace aero2::eval {

struct VariantResult {
  PlantVariant variant;
  ResultBounds bounds;                            // the limit of this perturbed plant
  std::vector<ControllerEvaluation> controllers;  // metrics only: the samples are dropped once measured
};

struct RobustnessReport {
  ResultBounds nominal;  // the configured plant's limit, what the "× nominal limit" column divides by
  std::vector<VariantResult> variants;
};

// Keeps the metrics of an evaluation and frees its sample records (a study holds many).
void drop_samples(std::vector<ControllerEvaluation>& results);

std::string robustness_markdown(const RobustnessReport& report);
std::string robustness_csv(const RobustnessReport& report);
std::string robustness_json(const RobustnessReport& report);
// robustness.md, robustness.csv, robustness.json in dir (created if needed). Throws std::runtime_error.
void write_robustness(const RobustnessReport& report, const std::filesystem::path& dir);

}  // namespace aero2::eval
