// The fit of the paper's pitch model to identification recordings (Schäfer et al., § System Model):
//
//   dθ/dt = ω
//   dω/dt = −(k_d/J_p)·ω − (d_S·m·g/J_p)·sin θ + 2·k_u·T(u) + d        θ_meas = θ − θ_0
//
// minimising the paper's L1 criterion Σ_k |θ_meas,k − θ_sim,k| + |ω_meas,k − ω_sim,k| over J_p, k_d, k_u,
// with d_S and m from Quanser's Aero 2 courseware. Beyond the paper, each switchable: the constant imbalance
// d, a thrust map T(u) = sign(u)·(v + β·v²/10 V), v = max(|u| − u_dz, 0) (dead-zone u_dz and curvature β),
// and the encoder's zero offset θ_0. The math, the choices and their reasons: docs/identification.md.
//
// The model is fitted in its normalised coefficients (gravity = d_S·m·g/J_p, damping = k_d/J_p, input_gain =
// 2·k_u: the form sim::PitchModel and every controller use); J_p, k_d, k_u follow one to one. Not real-time
// code.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "aero2/sim/plant_model.hpp"

namespace aero2::ident {

// Quanser's Aero 2 courseware (its pitch-parameter-estimation lab, aero2_parameters.m): total moving mass and
// the distance from the pivot to the body's centre of mass.
inline constexpr double kBodyMassKg = 1.07;     // M_b
inline constexpr double kCmDistanceM = 2.4e-3;  // D_m
inline constexpr double kGravity = 9.81;
inline constexpr double kThrustCurvatureRefV = 10.0;  // β's voltage scale

// The fitted quantities, in this order everywhere (vectors, the report).
enum Param : int {
  kGravityCoef,    // d_S·m·g/J_p [1/s²]
  kDampingCoef,    // k_d/J_p [1/s]
  kInputGain,      // 2·k_u [rad/(s²·V)]
  kImbalance,      // d [rad/s²]
  kDeadZone,       // u_dz [V]
  kCurvature,      // β [1]
  kEncoderOffset,  // θ_0 [rad]
  kParamCount
};
const char* param_name(int p);  // "gravity", "damping", ...
const char* param_unit(int p);

struct Extras {
  bool imbalance = true;
  bool dead_zone = true;
  bool thrust_curvature = false;
  bool encoder_offset = false;
};

// One experiment as the fit sees it: the measured pitch and the applied voltage each base tick (u[k] held
// from t_k to t_{k+1}; θ[k] read at t_k before u[k] was applied).
struct Series {
  std::string name;
  double period_s = 0.002;
  std::vector<double> pitch_rad;
  std::vector<double> voltage;
};

struct FitOptions {
  Extras extras;
  // Residuals closer than this to zero are smoothed (|r| ≈ √(r² + ε²) − ε): about a third of an encoder
  // count.
  double smoothing_rad = 7e-4;
  double derivative_half_width_s = 0.05;  // the non-causal ω estimate's window: ±50 ms
  double block_s = 10.0;                  // fit/validation blocks: every third is held out for validation
  int validation_every = 3;
  int max_iterations = 200;
};

struct ParamEstimate {
  bool fitted = false;  // switched on
  double value = 0.0;
  double std_error = 0.0;   // 1σ; +inf when the data do not constrain it
  bool determined = false;  // std_error small against the resolution the controllers need
  bool at_bound = false;
};

struct SignalFit {
  double nrmse_pitch = 0.0;  // RMSE / (max − min) of the measurement over the validation blocks
  double nrmse_rate = 0.0;
  double rmse_pitch_rad = 0.0;
  double rmse_rate_rad_s = 0.0;
};

// The simulated and measured traces of one series (for the figure and the report).
struct Trace {
  std::vector<double> t_s, pitch_meas, pitch_sim, rate_meas, rate_sim, voltage;
  std::vector<bool> validation;  // the sample lies in a validation block
};

struct FitResult {
  std::array<ParamEstimate, kParamCount> params{};
  std::vector<std::array<double, 2>> initial_state;  // per series: θ, ω at its first sample (fitted)
  // Physical parameters with d_S, m from the courseware; std from the covariance (delta method).
  double j_p = 0.0, j_p_std = 0.0;  // [kg·m²]
  double k_d = 0.0, k_d_std = 0.0;  // [N·m·s/rad]
  double k_u = 0.0, k_u_std = 0.0;  // [rad/(s²·V)]
  double criterion = 0.0;           // the L1 criterion over the fit blocks at the optimum
  double criterion_start = 0.0;     // at the equation-error start point
  std::size_t fit_samples = 0, validation_samples = 0;
  SignalFit fit_part, validation;
  double noise_std_rad = 0.0;  // of θ_meas − θ_sim over the fit blocks, high-passed
  std::string solver_status;
  int iterations = 0;
  bool converged = false;
  std::vector<Trace> traces;
  double wall_s = 0.0;
};

// Fits the model to the series jointly (one parameter set, each series its own initial state). Throws
// std::runtime_error when Ipopt cannot start.
FitResult fit(const std::vector<Series>& data, const FitOptions& options);

// The non-causal rate estimate: the slope of a least-squares line through the samples within ±half_width
// (one-sided at the ends). Zero phase, so ω_meas and θ_meas are compared at the same instant.
// Integrated autocorrelation time of a residual (1 for white noise): how many samples carry one sample's
// worth of independent information; the covariance of a least-squares fit scales with it.
double correlation_time(const std::vector<double>& residual);

std::vector<double> rate_estimate(const std::vector<double>& pitch, double period_s, double half_width_s);

// The identified model as sim::PitchModel, and a simulated bench with the fitted extras.
sim::PitchModel identified_model(const FitResult& r);

}  // namespace aero2::ident
