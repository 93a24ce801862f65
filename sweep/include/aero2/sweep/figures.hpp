// The figures of a merged sweep, drawn by PLplot like eval/src/plot.cpp (PNG for pages, SVG for papers,
// byte-identical for the same rows):
//   a grid over two keys: heatmap_profile_error and heatmap_worst_steady_error, one panel per controller,
//     the value written in each cell, a faulted cell hatched and marked FAULT, a missing one left blank;
//   a sweep over one key: lines, the two metrics over the key, one line per controller, a faulted point
//     drawn as a red cross.
// Other sweeps (three keys or more, two random keys) get no figure; write_sweep_figures says so.
//
// Not real-time code.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "aero2/sweep/merge.hpp"

namespace aero2::sweep {

// Returns the stems written (DIR/heatmap_profile_error, ...), or an empty list with `why` set.
std::vector<std::filesystem::path> write_sweep_figures(const Plan& plan, const std::vector<Row>& rows,
                                                       const std::filesystem::path& dir, std::string& why);

}  // namespace aero2::sweep
