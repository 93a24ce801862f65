// The figures of a merged sweep, drawn through eval/src/plot.cpp's PLplot pages (PNG for pages, SVG for
// papers, byte-identical for the same rows):
//   a grid over two keys: heatmap_profile_error and heatmap_worst_steady_error, one panel per controller,
//     all on one colour scale with its colour bar (HeatmapScale), the value written in each cell, a faulted
//     cell hatched and marked FAULT, a missing one left blank;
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

// The heatmaps' one colour scale, shared by every panel so that equal colours are equal numbers across
// controllers (a scale per panel drew LQI's 0.02° as dark as the PPO's 2.20°). The controllers' errors differ
// by orders of magnitude, so the scale is logarithmic when every value is positive and they span more than a
// factor of ten.
struct HeatmapScale {
  double lo = 0.0, hi = 1.0;
  bool log = false;

  // Over the finite values given (an empty list: 0 … 1, linear).
  static HeatmapScale of(const std::vector<double>& values);
  // Where v sits on the colour bar's axis (log10(v) on a logarithmic scale).
  double axis(double v) const;
  // 0 (light) … 1 (dark), clamped.
  double shade(double v) const;
};

// Returns the stems written (DIR/heatmap_profile_error, ...), or an empty list with `why` set.
std::vector<std::filesystem::path> write_sweep_figures(const Plan& plan, const std::vector<Row>& rows,
                                                       const std::filesystem::path& dir, std::string& why);

}  // namespace aero2::sweep
