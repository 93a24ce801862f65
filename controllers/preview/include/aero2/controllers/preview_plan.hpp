// The preview-optimal trajectory of a reference known in advance: the least ∫|r − θ| dt reachable from rest
// with |u| ≤ a voltage limit on the nonlinear design model (the simulated plant's right-hand side: gravity,
// damping, imbalance, thrust dead-zone, delivered-voltage scale, saturation), by direct transcription on
// Ipopt (docs/limit.md, *With preview*).
//
// Transcription: nodes t_k = k·h, k = 0 … N, variables per node [θ, ω, v, e⁺, e⁻] where v is the effective
// (post dead-zone) thrust voltage, piecewise linear between nodes, and e⁺ − e⁻ = θ − r with e± ≥ 0, so the
// objective (h/T)·Σ w_k (e⁺_k + e⁻_k) (trapezoid weights) is linear and smooth. The dynamics are trapezoidal
// collocation of dθ/dt = ω, dω/dt = f(θ, ω, v). The dead-zone's map u → v is monotone and onto
// [−v_max, v_max] (v_max = scale·u_max − dead_zone), so optimising over v is exact; the commanded voltage is
// recovered as u = sign(v)·(|v| + dead_zone)/scale. The beam starts at rest at the given pitch.
//
// Ipopt runs on MUMPS (the sparse, banded KKT system of 5·(N+1) variables) under the process-wide MUMPS mutex
// (mumps_lock.hpp). Nothing here is real-time safe: it allocates and solves for seconds. Callers plan before
// a run (the preview controller, preview_tracking_controller.hpp) or offline (eval::preview_limit).
#pragma once

#include <string>
#include <vector>

#include "aero2/sim/plant_model.hpp"

namespace aero2::ctl {

struct PreviewProblem {
  sim::PlantParams plant;             // the design model (noise and stops are not part of it)
  double voltage_limit = 24.0;        // |u| ≤ min(this, plant.voltage_limit)
  double step_s = 0.01;               // h: the collocation step; reference_rad[k] is r(k·h)
  std::vector<double> reference_rad;  // N + 1 samples
  double start_pitch_rad = 0.0;       // at rest there at t = 0
  // Bounds on θ (the pitch envelope the trajectory must stay in; default the plant's stops).
  double min_pitch_rad = -1.0821;
  double max_pitch_rad = 1.0821;
  int max_iterations = 3000;
  double tolerance = 1e-8;  // Ipopt's tol, on the objective in degrees
};

struct PreviewPlan {
  double step_s = 0.0;
  std::vector<double> pitch_rad;    // θ*_k
  std::vector<double> rate_rad_s;   // ω*_k
  std::vector<double> voltage;      // u*_k, commanded (dead zone and scale inverted), |u| ≤ the limit
  double mean_abs_error_rad = 0.0;  // the transcription's objective: (1/T)·trapezoid Σ |θ*_k − r_k|·h
  bool converged = false;           // Ipopt solved (to tolerance or acceptable level)
  std::string status;               // "solved", "acceptable", "iteration limit", "failed (…)"
  int iterations = 0;
  double solve_s = 0.0;      // wall time of the solve (with the wait for the MUMPS mutex)
  double solve_cpu_s = 0.0;  // CPU time of the solving thread (what a shared machine does not inflate)
};

// Solves the transcription. Throws std::invalid_argument on a malformed problem (fewer than two samples, a
// step ≤ 0, a non-finite sample, a voltage limit not above the dead-zone).
PreviewPlan plan_preview(const PreviewProblem& problem);

// The effective thrust voltage → the commanded voltage (the dead zone and the delivered scale inverted).
double commanded_voltage(const sim::PlantParams& plant, double effective_voltage) noexcept;

// CPU time of the calling thread [s] (CLOCK_THREAD_CPUTIME_ID).
double thread_cpu_s() noexcept;

}  // namespace aero2::ctl
