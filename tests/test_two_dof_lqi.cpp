// The MIMO LQI (controllers/two_dof_lqi.hpp) and the 2-DOF step protocol (eval/two_dof_protocol.hpp):
// the design against the 1-DOF LQI where the two must agree, the per-axis observers, bumpless reset, and
// issue 27's goal on the simulated 2-DOF plant (docs/two-dof.md).
#include <catch2/catch.hpp>
#include <cmath>
#include <iostream>
#include <numbers>

#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/controllers/two_dof_lqi.hpp"
#include "aero2/eval/two_dof_protocol.hpp"

using namespace aero2;

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;
}

TEST_CASE("integral_augmented appends one integrator of r − y per output", "[two_dof][lqi]") {
  const ctl::StateSpace plant = ctl::linearised_two_dof_model(sim::TwoDofModel{});
  const ctl::StateSpace aug = ctl::integral_augmented(plant);
  REQUIRE(aug.a.rows() == 6);
  REQUIRE(aug.b.cols() == 2);
  CHECK(aug.a.topLeftCorner(4, 4) == plant.a);
  CHECK(aug.a(4, 0) == -1.0);  // d x_θ/dt = r_θ − θ
  CHECK(aug.a(5, 1) == -1.0);  // d x_ψ/dt = r_ψ − ψ
  CHECK(aug.a.rightCols(2).isZero());
  CHECK(aug.b.topRows(4) == plant.b);
  CHECK(aug.b.bottomRows(2).isZero());
}

TEST_CASE("2-DOF LQI without coupling has the 1-DOF LQI's pitch gains", "[two_dof][lqi]") {
  // With b_py = b_yp = 0 the problem splits per axis: the pitch row must be the 1-DOF design (the same
  // lqr_gain on the same augmented pitch model), and no axis may feed the other.
  sim::TwoDofModel m;
  m.b_py = 0.0;
  m.b_yp = 0.0;
  ctl::TwoDofLqiParams p;
  p.model = m;
  p.q = {10.0, 5.0, 1.0, 0.5, 100.0, 20.0};
  p.r = {0.001, 0.003};
  const ctl::TwoDofLqi lqi(p);
  ctl::LqiParams one;
  one.model = sim::PitchModel{m.pitch_gravity, m.pitch_damping, m.b_pp};
  one.q = {10.0, 1.0, 100.0};
  one.r = 0.001;
  const ctl::LqiController lqi1(one);
  const auto& k = lqi.gain();
  CHECK(k(0, 0) == Approx(lqi1.gain()(0)).epsilon(1e-6));
  CHECK(k(0, 2) == Approx(lqi1.gain()(1)).epsilon(1e-6));
  CHECK(k(0, 4) == Approx(lqi1.gain()(2)).epsilon(1e-6));
  for (int j : {1, 3, 5}) CHECK(std::abs(k(0, j)) < 1e-9);
  for (int j : {0, 2, 4}) CHECK(std::abs(k(1, j)) < 1e-9);
}

TEST_CASE("2-DOF LQI: the nominal design is stable and couples the axes", "[two_dof][lqi]") {
  const ctl::TwoDofLqi lqi(ctl::TwoDofLqiParams{});
  const Eigen::VectorXcd poles = lqi.closed_loop_poles();
  REQUIRE(poles.size() == 6);
  for (Eigen::Index i = 0; i < poles.size(); ++i) CHECK(poles(i).real() < -0.1);
  // Each integrator drives both motors (the coupling is decoupled by the gain, not ignored).
  CHECK(std::abs(lqi.gain()(1, 4)) > 1e-3);
  CHECK(std::abs(lqi.gain()(0, 5)) > 1e-3);
}

TEST_CASE("2-DOF LQI reset is bumpless and the observers track both axes", "[two_dof][lqi]") {
  ctl::TwoDofLqi lqi(ctl::TwoDofLqiParams{});
  ctl::TwoDofMeasurement m{10 * kDeg, 1.5, 3.0, -2.0};
  lqi.reset(m);
  const ctl::TwoDofVoltages u = lqi.update(m, ctl::TwoDofReference{m.pitch_rad, m.yaw_rad});
  CHECK(u.pitch_rotor == Approx(3.0).margin(1e-9));
  CHECK(u.yaw_rotor == Approx(-2.0).margin(1e-9));

  // Open loop on the plant with both rotors on: the estimated rates follow the true ones.
  sim::TwoDofPlant plant(sim::TwoDofPlantParams{});
  plant.reset({});
  ctl::TwoDofLqi obs(ctl::TwoDofLqiParams{});
  ctl::TwoDofMeasurement meas;
  obs.reset(meas);
  double worst_pitch = 0.0;
  double worst_yaw = 0.0;
  for (int k = 0; k < 10000; ++k) {  // 20 s: 2 s to converge, then compare
    const double vp = 2.0 + std::sin(0.5 * k * 0.002);
    const double vy = 1.0;
    const sim::TwoDofCounts c = plant.encoder_counts();
    meas.pitch_rad = plant.pitch_counts_to_rad(c.pitch);
    meas.yaw_rad = plant.yaw_counts_to_rad(c.yaw);
    (void)obs.update(meas, {});
    if (k > 1000) {
      worst_pitch =
          std::max(worst_pitch, std::abs(obs.estimated_rates()(0) - plant.state().pitch_rate_rad_s));
      worst_yaw = std::max(worst_yaw, std::abs(obs.estimated_rates()(1) - plant.state().yaw_rate_rad_s));
    }
    plant.advance(vp, vy, 0.002);
    meas.applied_pitch_rotor_v = vp;
    meas.applied_yaw_rotor_v = vy;
  }
  // Quantisation (0.18° and 0.088° a count) bounds how well a 2-ms rate can be known.
  INFO("worst rate errors: pitch " << worst_pitch << " rad/s, yaw " << worst_yaw << " rad/s");
  CHECK(worst_pitch < 0.05);
  CHECK(worst_yaw < 0.05);
}

TEST_CASE("2-DOF LQI meets the issue 27 goal on the 2-DOF protocol", "[two_dof][lqi][protocol]") {
  // Issue 27: LQI mean Mp ≤ 5 % on pitch steps up to ±20° and yaw steps up to ±90°, |e∞| ≤ 0.1° per axis,
  // the held axis' excursion ≤ 2°. Quantised encoders (pitch 2048, yaw 4096 counts/rev), no noise.
  const eval::TwoDofProtocolResult r =
      eval::run_two_dof_lqi_protocol(sim::TwoDofPlantParams{}, ctl::TwoDofLqiParams{});
  std::cout << "2-DOF LQI on the 2-DOF protocol (nominal plant):\n" << eval::two_dof_table_markdown(r);
  for (const auto& s : r.steps) {
    INFO(s.step.name());
    CHECK(s.finite);
    CHECK(std::abs(s.stepped.steady_state_error) <= 0.1);
    CHECK(s.held_excursion_deg <= 2.0);
    CHECK(s.held_excursion_true_deg <= 2.0);
    CHECK(std::abs(s.held_final_deg) <= 0.1);
    CHECK(std::isfinite(s.stepped.rise_time_s));
  }
  CHECK(r.steps.size() == 12);
  CHECK(r.pitch.mean_overshoot_pct <= 5.0);
  CHECK(r.yaw.mean_overshoot_pct <= 5.0);
  CHECK(r.pitch.max_abs_steady_state_error_deg <= 0.1);
  CHECK(r.yaw.max_abs_steady_state_error_deg <= 0.1);
  CHECK(r.pitch.max_held_excursion_deg <= 2.0);
  CHECK(r.yaw.max_held_excursion_deg <= 2.0);
  CHECK(r.pitch.max_held_excursion_true_deg <= 2.0);
  CHECK(r.yaw.max_held_excursion_true_deg <= 2.0);
}

TEST_CASE("2-DOF LQI keeps the goal on plants whose assumed numbers are off", "[two_dof][lqi][protocol]") {
  // The yaw damping and the coupling gains are assumed (docs/two-dof.md): the LQI designed on the nominal
  // model, run on plants with the other public yaw dampings (the EPFL lab's Aero 2 fit 0.0084/0.0238; the
  // first-generation Aero's D_y/J_y with the Aero 2's J_y) and with both couplings 30 % off; and with the
  // 1-DOF robustness study's encoder noise (σ = 0.1°, docs/evaluation.md) on both axes. Under noise Mp is
  // not judged: on the measured angle its peak is the largest of ~30,000 noisy samples (≈ 4σ = 0.4° beyond a
  // 5° step, 8 %), as the 1-DOF LQI's 5.36 % on its noise0.1 plant (docs/results.md).
  struct Variant {
    const char* name;
    double yaw_damping;  // 0: nominal
    double coupling_scale;
    double noise_deg;
  };
  const Variant variants[] = {{"yaw damping 0.353/s", 0.0084 / 0.0238, 1.0, 0.0},
                              {"yaw damping 0.924/s", 0.0220 / 0.0238, 1.0, 0.0},
                              {"couplings x0.7", 0.0, 0.7, 0.0},
                              {"couplings x1.3", 0.0, 1.3, 0.0},
                              {"noise 0.1 deg", 0.0, 1.0, 0.1}};
  for (const Variant& v : variants) {
    sim::TwoDofPlantParams plant;
    if (v.yaw_damping > 0.0) plant.model.yaw_damping = v.yaw_damping;
    plant.model.b_py *= v.coupling_scale;
    plant.model.b_yp *= v.coupling_scale;
    plant.noise_std_rad = v.noise_deg * kDeg;
    const eval::TwoDofProtocolResult r = eval::run_two_dof_lqi_protocol(plant, ctl::TwoDofLqiParams{});
    std::cout << "2-DOF LQI, plant with " << v.name << ":\n"
              << eval::two_dof_table_markdown(r).substr(
                     eval::two_dof_table_markdown(r).find("\n| stepped axis") + 1);
    INFO(v.name);
    if (v.noise_deg == 0.0) {
      CHECK(r.pitch.mean_overshoot_pct <= 5.0);
      CHECK(r.yaw.mean_overshoot_pct <= 5.0);
    }
    CHECK(r.pitch.max_abs_steady_state_error_deg <= 0.1);
    CHECK(r.yaw.max_abs_steady_state_error_deg <= 0.1);
    CHECK(r.pitch.max_held_excursion_deg <= 2.0);
    CHECK(r.yaw.max_held_excursion_deg <= 2.0);
    CHECK(r.pitch.max_held_excursion_true_deg <= 2.0);
    CHECK(r.yaw.max_held_excursion_true_deg <= 2.0);
  }
}

TEST_CASE("2-DOF protocol: an LQI designed without the coupling misses the goal",
          "[two_dof][lqi][protocol]") {
  // The protocol's metrics see the coupling: the same weights designed on a model with b_py = b_yp = 0, run
  // on the coupled plant, leave the held axis far off (measured here: 71° and 62° excursions).
  ctl::TwoDofLqiParams uncoupled;
  uncoupled.model.b_py = 0.0;
  uncoupled.model.b_yp = 0.0;
  const eval::TwoDofProtocolResult r = eval::run_two_dof_lqi_protocol(sim::TwoDofPlantParams{}, uncoupled);
  CHECK(r.pitch.max_held_excursion_deg > 2.0);
  CHECK(r.yaw.max_held_excursion_deg > 2.0);
  CHECK(std::max(r.pitch.max_abs_steady_state_error_deg, r.yaw.max_abs_steady_state_error_deg) > 0.1);
}
