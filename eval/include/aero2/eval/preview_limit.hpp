// The physical limit of tracking *with preview*: the least mean |r − θ| reachable from rest with
// |u| ≤ the voltage limit on the nonlinear design model when the whole reference is known ahead, for any
// reference (steps, ramps, sines, chirps, recorded trajectories). docs/limit.md, *With preview*.
//
// preview_limit() solves the direct transcription of ctl::plan_preview (trapezoidal collocation, |e| by
// slacks, Ipopt on MUMPS) and then replays the optimal voltage on the simulated plant's own RK4 at 0.1 ms,
// scoring ∫|θ − r(t)| dt against the profile itself: the replayed trajectory is feasible (|u| ≤ the limit),
// so its score is achievable, and the transcription's objective converges to it as the step shrinks.
//
// linear_preview_limit() is the independent check: a linear programme on the linear model (sin θ ≈ θ),
// discretised exactly under a zero-order hold, |e| by slacks (convex: its optimum is global), solved by
// Ipopt as an LP. The two agree where the linear model does (small angles), within the gap between sin θ and
// θ that the LP's trajectory replayed on the nonlinear model measures.
//
// Not real-time safe; seconds per 80 s of reference (docs/limit.md gives the measured cost).
#pragma once

#include <string>
#include <vector>

#include "aero2/rt/reference_profile.hpp"
#include "aero2/sim/plant_model.hpp"

namespace aero2::eval {

struct PreviewLimitOptions {
  double step_s = 0.01;         // transcription step (docs/limit.md: why 10 ms, and the 5-ms check)
  double replay_step_s = 1e-4;  // the replay's integration step
};

struct PreviewLimit {
  double duration_s = 0.0;
  double mean_abs_error_rad = 0.0;         // the transcription's objective (trapezoid over its nodes)
  double replay_mean_abs_error_rad = 0.0;  // the optimal voltage replayed on the plant, scored on r(t)
  bool converged = false;
  std::string status;
  int iterations = 0;
  double solve_s = 0.0;           // wall time of the solve
  double solve_cpu_s = 0.0;       // its CPU time
  std::vector<double> pitch_rad;  // θ* at the transcription's nodes
  std::vector<double> voltage;    // u* at the nodes (commanded voltage)
};

// The reference sampled at k·step_s, k = 0 … round(duration / step).
std::vector<double> sample_reference(const rt::ReferenceProfile& profile, double step_s);

// From rest at the profile's first value. Throws std::invalid_argument on an empty profile.
PreviewLimit preview_limit(const sim::PlantParams& plant, double voltage_limit,
                           const rt::ReferenceProfile& profile, const PreviewLimitOptions& options = {});

// The LP check on the linear model (same plant parameters, sin θ replaced by θ). Its replay score is the
// LP's voltage replayed on the nonlinear plant.
PreviewLimit linear_preview_limit(const sim::PlantParams& plant, double voltage_limit,
                                  const rt::ReferenceProfile& profile,
                                  const PreviewLimitOptions& options = {});

// A voltage sequence at nodes k·node_step_s (linear between nodes) replayed on the plant from rest at
// start_pitch; the mean of |θ − r(t)| over the profile.
double replay_mean_abs_error(const sim::PlantParams& plant, double voltage_limit,
                             const rt::ReferenceProfile& profile, const std::vector<double>& voltage,
                             double node_step_s, bool piecewise_constant, double replay_step_s);

}  // namespace aero2::eval
