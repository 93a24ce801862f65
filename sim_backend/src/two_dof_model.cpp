#include "aero2/sim/two_dof_model.hpp"

#include <cmath>

namespace aero2::sim {

TwoDofModel two_dof_model_from(const PitchModel& pitch) {
  const TwoDofModel nominal;
  TwoDofModel m;
  m.pitch_gravity = pitch.gravity;
  m.pitch_damping = pitch.damping;
  const double scale = 0.5 * pitch.input_gain / nominal.b_pp;
  m.b_pp = nominal.b_pp * scale;
  m.b_py = nominal.b_py * scale;
  m.b_yp = nominal.b_yp * scale;
  m.b_yy = nominal.b_yy * scale;
  return m;
}

TwoDofAcceleration two_dof_acceleration(const TwoDofModel& m, const TwoDofState& x, double v_pitch_rotor,
                                        double v_yaw_rotor, double pitch_imbalance) {
  TwoDofAcceleration acc;
  acc.pitch = -m.pitch_damping * x.pitch_rate_rad_s - m.pitch_gravity * std::sin(x.pitch_rad) +
              m.b_pp * v_pitch_rotor + m.b_py * v_yaw_rotor + pitch_imbalance;
  acc.yaw = -m.yaw_damping * x.yaw_rate_rad_s +
            std::cos(x.pitch_rad) * (m.b_yp * v_pitch_rotor + m.b_yy * v_yaw_rotor);
  return acc;
}

TwoDofLinearisation linearise(const TwoDofModel& m, const TwoDofState& x0, double v_pitch_rotor,
                              double v_yaw_rotor) {
  TwoDofLinearisation l;
  const double c = std::cos(x0.pitch_rad);
  const double s = std::sin(x0.pitch_rad);
  l.a[0][2] = 1.0;  // dθ/dt = θ̇
  l.a[1][3] = 1.0;  // dψ/dt = ψ̇
  l.a[2][0] = -m.pitch_gravity * c;
  l.a[2][2] = -m.pitch_damping;
  l.a[3][0] = -s * (m.b_yp * v_pitch_rotor + m.b_yy * v_yaw_rotor);  // the yaw torques' cos θ share
  l.a[3][3] = -m.yaw_damping;
  l.b[2][0] = m.b_pp;
  l.b[2][1] = m.b_py;
  l.b[3][0] = c * m.b_yp;
  l.b[3][1] = c * m.b_yy;
  return l;
}

}  // namespace aero2::sim
