// Identification of the 2-DOF model (sim/two_dof_model.hpp, docs/two-dof.md "Identification"):
//
//   θ̈ = −pitch_damping·θ̇ − pitch_gravity·sin θ + b_pp·T(v_p) + b_py·T(v_y) + d_θ
//   ψ̈ = −yaw_damping·ψ̇ + cos θ·(b_yp·T(v_p) + b_yy·T(v_y)) + d_ψ
//
// The experiment: the 2-DOF LQI holds both axes at 0 (the beam stays off its stops) while an independent PRBS
// (ctl::ExcitationPlan, two different register lengths and bit times, so uncorrelated) is added to each
// motor's voltage. The record is in memory (TwoDofRecord), not yet a recording file: the daemon is still
// 1-DOF.
//
// The fit: equation-error least squares on state-variable-filtered signals. Every signal passes the same
// filter F(s) = λ³/(s + λ)³, which gives θ̈, θ̇ of the filtered angle without differencing noise; the model is
// linear in its nine coefficients, so one QR solve per axis. Not real-time code (vectors, QR).
#pragma once

#include <string>
#include <vector>

#include "aero2/controllers/excitation_plan.hpp"
#include "aero2/controllers/two_dof_lqi.hpp"
#include "aero2/sim/two_dof_plant.hpp"

namespace aero2::ident {

// One 2-DOF experiment: the encoders' angles read at t_k and the voltages commanded then (held t_k..t_{k+1}).
struct TwoDofRecord {
  double period_s = 0.002;
  double pitch_count_rad = 0.0;  // one encoder count (the quantisation the fit corrects for)
  double yaw_count_rad = 0.0;
  std::vector<double> pitch_rad, yaw_rad;
  std::vector<double> v_pitch_rotor, v_yaw_rotor;
};

struct TwoDofExperiment {
  ctl::TwoDofLqiParams lqi;  // holds θ = ψ = 0; designed on the nominal model, not the plant's
  double settle_s = 2.0;     // LQI alone first
  // PRBS on each motor; amplitude 0 turns a motor's excitation off.
  ctl::ExcitationSpec pitch_rotor;
  ctl::ExcitationSpec yaw_rotor;
};

// 150 s: motor 0 ±6 V, 11-bit register, 0.1-s bits; motor 1 ±6 V, 10-bit register, 0.14-s bits.
TwoDofExperiment default_two_dof_experiment();

// Runs the experiment on the plant (reset to rest at 0) under a virtual 2-ms clock. Throws
// std::invalid_argument for a plan that cannot be played at the LQI's period.
TwoDofRecord run_two_dof_experiment(sim::TwoDofPlant& plant, const TwoDofExperiment& experiment);

struct TwoDofFitOptions {
  double filter_bandwidth_rad_s = 8.0;  // λ of the state-variable filter
  double skip_s = 3.0;                  // the filter's start transient (≈ 24/λ) is left out
  // The thrust map the plant applies before the model (two_dof_plant.hpp): the dead-zone from the 1-DOF
  // identification (docs/identification.md) and the amplifiers' limit.
  double dead_zone_v = 0.0;
  double voltage_limit = 24.0;
  // A coefficient is "determined" when its 1σ standard error is below this fraction of its value (the
  // coupling gains' goal is 5 %; measured: ≤ 1.6 % with both motors excited, ≥ 2.6 % on the biased b_py of
  // one motor's excitation, docs/two-dof.md).
  double max_relative_std = 0.02;
};

struct TwoDofEstimate {
  double value = 0.0;
  double std_error = 0.0;  // 1σ, from the residual variance times its correlation time
  double vif = 0.0;  // variance inflation factor: 1 / (share of its regressor the others do not explain)
  bool determined = false;
};

struct TwoDofFitResult {
  TwoDofEstimate pitch_gravity, pitch_damping, b_pp, b_py, pitch_offset;  // pitch row (offset: d_θ)
  TwoDofEstimate yaw_damping, b_yp, b_yy, yaw_offset;                     // yaw row (offset: d_ψ)
  sim::TwoDofModel model;          // the fitted model (meaningful only if determined)
  bool determined = false;         // the four input gains and the yaw damping are determined
  std::string diagnosis;           // what is not determined and why, empty when determined
  double input_correlation = 0.0;  // of the two filtered thrust voltages (±1: one motor's data only)
  std::size_t samples = 0;
  double pitch_residual_rms = 0.0;  // of the filtered equation [rad/s²]
  double yaw_residual_rms = 0.0;
};

// Fits the record. Throws std::invalid_argument for a record too short or of unequal lengths.
TwoDofFitResult fit_two_dof(const TwoDofRecord& record, const TwoDofFitOptions& options);

}  // namespace aero2::ident
