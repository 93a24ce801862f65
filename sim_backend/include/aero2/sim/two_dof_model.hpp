// The Aero 2 in its 2-DOF helicopter configuration: pitch θ (positive nose up) and yaw ψ (positive
// counter-clockwise seen from above), the front rotor (motor 0, voltage v_p) horizontal and the back rotor
// (motor 1, v_y) vertical. Each rotor's thrust acts on both axes: the main thrust torques and the
// cross-coupling reaction torques (Quanser's Aero courseware model, docs/two-dof.md):
//
//   dθ̇/dt = −pitch_damping·θ̇ − pitch_gravity·sin θ + b_pp·v_p + b_py·v_y
//   dψ̇/dt = −yaw_damping·ψ̇ + cos θ·(b_yp·v_p + b_yy·v_y)
//
// Gravity acts on pitch only, as the 1-DOF model's pendulum term (Schäfer et al., eq. 1); the yaw axis turns
// freely (slip ring) and has no stiffness. cos θ: both yaw torques act about the pitched body's vertical, so
// the vertical yaw shaft sees their cos θ share (rigid-body geometry, our addition: Quanser's linear model is
// this at θ = 0). b_xy = K_xy/J_x are the B-matrix entries of the courseware's linear model [rad/(s²·V)].
//
// The coefficients are per motor volt of thrust voltage (after saturation and dead-zone, two_dof_plant.hpp).
// Plain data and arithmetic: every function here is real-time safe.
#pragma once

#include <array>

#include "aero2/sim/plant_model.hpp"

namespace aero2::sim {

// The public first-generation Aero values the yaw and coupling gains are scaled from (Quanser's Aero
// courseware parameter file, as in public lab repositories; docs/two-dof.md): thrust-torque constants
// [N·m/V] and viscous damping [N·m·s/rad]. Not the Aero 2's: only their ratios are used.
namespace aero1 {
constexpr double kPitchFromPitchRotor = 0.0011;  // K_pp
constexpr double kPitchFromYawRotor = 0.0021;    // K_py
constexpr double kYawFromPitchRotor = -0.0027;   // K_yp
constexpr double kYawFromYawRotor = 0.0022;      // K_yy
constexpr double kPitchDamping = 0.0071116;      // D_p
constexpr double kYawDamping = 0.0220;           // D_y
}  // namespace aero1

// The Aero 2's moments of inertia [kg·m²] (the "AERO 2" values of the EPFL helicopter lab's parameter file).
constexpr double kAero2PitchInertia = 2.32e-2;  // J_p
constexpr double kAero2YawInertia = 2.38e-2;    // J_y

struct TwoDofModel {
  // The paper's 1-DOF pitch numbers, unchanged (PitchModel): gravity = d_S·m·g/J_p, damping = k_d/J_p, and
  // b_pp = k_u, one rotor's share of the 1-DOF input gain 2·k_u (both rotors there, one here).
  double pitch_gravity = PitchModel{}.gravity;  // [1/s²]
  double pitch_damping = PitchModel{}.damping;  // [1/s]
  double b_pp = 0.5 * PitchModel{}.input_gain;  // pitch from the pitch rotor [rad/(s²·V)]
  // Assumed (docs/two-dof.md): the first-generation Aero's ratios to K_pp, times b_pp; the yaw row also
  // times J_p/J_y of the Aero 2.
  double b_py = b_pp * aero1::kPitchFromYawRotor / aero1::kPitchFromPitchRotor;  // pitch from the yaw rotor
  double b_yp = b_pp * aero1::kYawFromPitchRotor / aero1::kPitchFromPitchRotor * kAero2PitchInertia /
                kAero2YawInertia;  // yaw from the pitch rotor (reaction torque; negative)
  double b_yy = b_pp * aero1::kYawFromYawRotor / aero1::kPitchFromPitchRotor * kAero2PitchInertia /
                kAero2YawInertia;  // yaw from the yaw rotor
  // Assumed: the first-generation Aero's D_y/D_p times the paper's pitch damping, times J_p/J_y of the
  // Aero 2 (the Aero 2's pitch bearing is ~6.5× less damped than the Aero's; the same for yaw).
  double yaw_damping = PitchModel{}.damping * aero1::kYawDamping / aero1::kPitchDamping * kAero2PitchInertia /
                       kAero2YawInertia;
};

// The 2-DOF model with the pitch numbers of a 1-DOF model (e.g. the configuration's `model:`) and the yaw and
// coupling gains scaled with it (b_py, b_yp, b_yy keep their ratios to b_pp).
TwoDofModel two_dof_model_from(const PitchModel& pitch);

// x = (θ, ψ, θ̇, ψ̇), the order of the courseware's state-space model.
struct TwoDofState {
  double pitch_rad = 0.0;
  double yaw_rad = 0.0;
  double pitch_rate_rad_s = 0.0;
  double yaw_rate_rad_s = 0.0;
};

struct TwoDofAcceleration {
  double pitch = 0.0;  // [rad/s²]
  double yaw = 0.0;
};

// The model's angular accelerations for a state and the two rotors' thrust voltages (v_p, v_y), plus a
// constant pitch acceleration (the beam's imbalance, as in the 1-DOF model).
TwoDofAcceleration two_dof_acceleration(const TwoDofModel& m, const TwoDofState& x, double v_pitch_rotor,
                                        double v_yaw_rotor, double pitch_imbalance = 0.0);

// Jacobians of dx/dt = f(x, v) at (x0, v0): A = ∂f/∂x (4×4), B = ∂f/∂v (4×2), row-major, state order as in
// TwoDofState, inputs (v_p, v_y). At x0 = 0 (any v0 with ψ̇ free) it is the courseware's linear model with
// K_sp/J_p = pitch_gravity.
struct TwoDofLinearisation {
  std::array<std::array<double, 4>, 4> a{};
  std::array<std::array<double, 2>, 4> b{};
};
TwoDofLinearisation linearise(const TwoDofModel& m, const TwoDofState& x0, double v_pitch_rotor = 0.0,
                              double v_yaw_rotor = 0.0);

}  // namespace aero2::sim
