// The 2-DOF model and simulated plant (sim/two_dof_model.hpp, sim/two_dof_plant.hpp; docs/two-dof.md):
// the linearisation against finite differences of the model, the parameters and their signs, the 1-DOF
// bench effects carried over (checked against SimPlant itself), the free yaw axis and its encoder.
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "aero2/sim/plant_model.hpp"
#include "aero2/sim/two_dof_model.hpp"
#include "aero2/sim/two_dof_plant.hpp"

using namespace aero2::sim;

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;

// dx/dt of the model as a 4-vector in TwoDofState's order.
std::array<double, 4> rhs(const TwoDofModel& m, const std::array<double, 4>& x, double vp, double vy) {
  const TwoDofState s{x[0], x[1], x[2], x[3]};
  const TwoDofAcceleration a = two_dof_acceleration(m, s, vp, vy);
  return {x[2], x[3], a.pitch, a.yaw};
}
}  // namespace

TEST_CASE("2-DOF linearisation matches central finite differences of the model", "[two_dof][model]") {
  const TwoDofModel m;
  struct Point {
    std::array<double, 4> x;
    double vp, vy;
  };
  // At rest; pitched with both rotors on; nose down and turning; near the stops.
  const Point points[] = {{{0.0, 0.0, 0.0, 0.0}, 0.0, 0.0},
                          {{20 * kDeg, 1.0, 0.3, -0.5}, 3.0, -2.0},
                          {{-35 * kDeg, -7.0, -1.0, 2.0}, -5.0, 8.0},
                          {{60 * kDeg, 100.0, 0.0, 0.0}, 12.0, 12.0}};
  const double h = 1e-6;
  for (const Point& p : points) {
    const TwoDofLinearisation l = linearise(m, TwoDofState{p.x[0], p.x[1], p.x[2], p.x[3]}, p.vp, p.vy);
    for (int j = 0; j < 4; ++j) {
      auto xp = p.x, xm = p.x;
      xp[j] += h;
      xm[j] -= h;
      const auto fp = rhs(m, xp, p.vp, p.vy);
      const auto fm = rhs(m, xm, p.vp, p.vy);
      for (int i = 0; i < 4; ++i) {
        INFO("A(" << i << "," << j << ") at θ = " << p.x[0] / kDeg << "°");
        CHECK(l.a[i][j] == Approx((fp[i] - fm[i]) / (2 * h)).margin(1e-8));
      }
    }
    for (int j = 0; j < 2; ++j) {
      const double dvp = j == 0 ? h : 0.0;
      const double dvy = j == 1 ? h : 0.0;
      const auto fp = rhs(m, p.x, p.vp + dvp, p.vy + dvy);
      const auto fm = rhs(m, p.x, p.vp - dvp, p.vy - dvy);
      for (int i = 0; i < 4; ++i) {
        INFO("B(" << i << "," << j << ") at θ = " << p.x[0] / kDeg << "°");
        CHECK(l.b[i][j] == Approx((fp[i] - fm[i]) / (2 * h)).margin(1e-8));
      }
    }
  }
}

TEST_CASE("2-DOF model at rest is the courseware's linear model with the paper's pitch numbers",
          "[two_dof][model]") {
  const TwoDofModel m;
  // The paper's 1-DOF numbers (Schäfer et al. Sec. II-A): one rotor's share of b = 0.0682.
  CHECK(m.pitch_gravity == 0.8185);
  CHECK(m.pitch_damping == 0.0503);
  CHECK(m.b_pp == Approx(0.0341).epsilon(1e-12));
  // The assumed yaw and coupling gains (docs/two-dof.md's table), and their signs: the pitch rotor's reaction
  // torque turns the yaw negative, everything else is positive.
  CHECK(m.b_py == Approx(0.0341 * 0.0021 / 0.0011).epsilon(1e-12));
  CHECK(m.b_yp == Approx(-0.0341 * 0.0027 / 0.0011 * 0.0232 / 0.0238).epsilon(1e-12));
  CHECK(m.b_yy == Approx(0.0341 * 0.0022 / 0.0011 * 0.0232 / 0.0238).epsilon(1e-12));
  CHECK(m.yaw_damping == Approx(0.0503 * 0.0220 / 0.0071116 * 0.0232 / 0.0238).epsilon(1e-12));
  CHECK(m.b_py == Approx(0.06510).margin(1e-5));
  CHECK(m.b_yp == Approx(-0.08159).margin(1e-5));
  CHECK(m.b_yy == Approx(0.06648).margin(1e-5));
  CHECK(m.yaw_damping == Approx(0.1517).margin(1e-4));

  const TwoDofLinearisation l = linearise(m, TwoDofState{}, 5.0, -3.0);  // voltages do not matter at θ = 0
  const double a_ref[4][4] = {
      {0, 0, 1, 0}, {0, 0, 0, 1}, {-m.pitch_gravity, 0, -m.pitch_damping, 0}, {0, 0, 0, -m.yaw_damping}};
  const double b_ref[4][2] = {{0, 0}, {0, 0}, {m.b_pp, m.b_py}, {m.b_yp, m.b_yy}};
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) CHECK(l.a[i][j] == a_ref[i][j]);
    for (int j = 0; j < 2; ++j) CHECK(l.b[i][j] == b_ref[i][j]);
  }
  // Controllable from the two rotors: the 2×2 input block is invertible (det ≈ 0.0076, both terms add).
  CHECK(m.b_pp * m.b_yy - m.b_py * m.b_yp == Approx(0.00758).margin(1e-4));
}

TEST_CASE("2-DOF model from a 1-DOF model keeps the coupling ratios", "[two_dof][model]") {
  const TwoDofModel nominal;
  const TwoDofModel m = two_dof_model_from(PitchModel{0.9, 0.07, 0.05});
  CHECK(m.pitch_gravity == 0.9);
  CHECK(m.pitch_damping == 0.07);
  CHECK(m.b_pp == Approx(0.025).epsilon(1e-12));
  CHECK(m.b_py / m.b_pp == Approx(nominal.b_py / nominal.b_pp).epsilon(1e-12));
  CHECK(m.b_yp / m.b_pp == Approx(nominal.b_yp / nominal.b_pp).epsilon(1e-12));
  CHECK(m.b_yy / m.b_pp == Approx(nominal.b_yy / nominal.b_pp).epsilon(1e-12));
  CHECK(m.yaw_damping == nominal.yaw_damping);
}

TEST_CASE("2-DOF plant: each motor's thrust map is the 1-DOF plant's", "[two_dof][plant]") {
  PlantParams one;
  one.dead_zone_v = 1.2;
  one.delivered_voltage_scale = 0.9;
  one.voltage_limit = 18.0;
  const SimPlant sim(one);
  const TwoDofPlant two(two_dof_plant_params_from(one));
  for (double v = -30.0; v <= 30.0; v += 0.05) {
    INFO("v = " << v);
    CHECK(two.thrust_voltage(v) == sim.thrust_voltage(v));
  }
}

TEST_CASE("2-DOF plant with the yaw rotor off reproduces the 1-DOF plant on one rotor", "[two_dof][plant]") {
  // With v_y = 0 the pitch obeys the 1-DOF model with input gain b_pp (one rotor): stops, imbalance,
  // dead-zone, saturation, sub-steps and pitch encoder carried over must give the same pitch to rounding.
  PlantParams one;
  one.model.input_gain = 0.0341;  // one rotor: the 1-DOF plant's motor0_only case (docs/bench.md)
  one.imbalance = 0.2;
  one.dead_zone_v = 0.8;
  one.stop_min_rad = -45 * kDeg;
  one.stop_max_rad = 45 * kDeg;
  SimPlant sim(one);
  TwoDofPlantParams p2 = two_dof_plant_params_from(one);
  CHECK(p2.model.b_pp == Approx(0.0341 / 2).epsilon(1e-12));  // from the 1-DOF gain 2·k_u: half
  p2.model.b_pp = 0.0341;                                     // the one rotor of this comparison
  TwoDofPlant two(p2);
  sim.reset({});
  two.reset({});
  double max_diff = 0.0;
  int stop_hits = 0;
  for (int k = 0; k < 20000; ++k) {  // 40 s at 2 ms; ±24 V square wave drives the beam into both stops
    const double u = ((k / 1500) % 2 == 0 ? 24.0 : -24.0) * (k < 10000 ? 1.0 : 0.05);
    sim.advance(u, 0.002);
    two.advance(u, 0.0, 0.002);
    max_diff = std::max(max_diff, std::abs(sim.state().pitch_rad - two.state().pitch_rad));
    if (std::abs(two.state().pitch_rad) >= 45 * kDeg - 1e-12) ++stop_hits;
    REQUIRE(sim.encoder_counts() == two.encoder_counts().pitch);
  }
  CHECK(max_diff < 1e-12);
  CHECK(stop_hits > 0);
}

TEST_CASE("2-DOF plant: coupling signs, free yaw over whole turns and the yaw encoder", "[two_dof][plant]") {
  const TwoDofPlantParams p;
  CHECK(p.yaw_encoder_counts_per_rev == 4096);
  SECTION("the pitch rotor lifts the nose and turns the yaw negative") {
    TwoDofPlant plant(p);
    plant.reset({});
    plant.advance(4.0, 0.0, 0.5);
    CHECK(plant.state().pitch_rate_rad_s > 0.0);
    CHECK(plant.state().yaw_rate_rad_s < 0.0);
  }
  SECTION("the yaw rotor turns the yaw positive, lifts the nose, and the yaw keeps turning") {
    TwoDofPlant plant(p);
    plant.reset({});
    const double v = 2.0;
    for (int k = 0; k < 200000; ++k) plant.advance(0.0, v, 0.002);  // 400 s: the pitch decays as e^(−0.025 t)
    const TwoDofState& s = plant.state();
    // Steady state: sin θ = b_py·v/gravity; ψ̇ = cos θ·b_yy·v/d_y.
    const double theta = std::asin(p.model.b_py * v / p.model.pitch_gravity);
    CHECK(s.pitch_rad == Approx(theta).margin(1e-4));
    CHECK(s.yaw_rate_rad_s == Approx(std::cos(theta) * p.model.b_yy * v / p.model.yaw_damping).epsilon(1e-3));
    CHECK(s.yaw_rad > 4 * std::numbers::pi);  // more than two turns: no stop, no wrap
    const TwoDofCounts c = plant.encoder_counts();
    CHECK(c.yaw == static_cast<std::int32_t>(std::floor(s.yaw_rad / (2 * std::numbers::pi) * 4096)));
    CHECK(plant.yaw_counts_to_rad(c.yaw) == Approx(s.yaw_rad).margin(2 * std::numbers::pi / 4096));
    CHECK(plant.pitch_counts_to_rad(c.pitch) == Approx(s.pitch_rad).margin(2 * std::numbers::pi / 2048));
  }
  SECTION("the encoders read zero at their offsets and the noise is reproducible") {
    TwoDofPlantParams pn = p;
    pn.noise_std_rad = 0.1 * kDeg;
    TwoDofPlant plant(pn);
    plant.reset({0.1, 2.0, 0.0, 0.0}, 0.1, 2.0);
    std::vector<std::int32_t> first;
    for (int k = 0; k < 100; ++k) first.push_back(plant.encoder_counts().yaw);
    plant.reset({0.1, 2.0, 0.0, 0.0}, 0.1, 2.0);
    for (int k = 0; k < 100; ++k) CHECK(plant.encoder_counts().yaw == first[static_cast<std::size_t>(k)]);
    int nonzero = 0;
    for (auto c : first) nonzero += c != 0;
    CHECK(nonzero > 10);                           // noise of σ = 0.1° is ≈ 1 count at 0.088°/count
    for (auto c : first) CHECK(std::abs(c) < 20);  // and centred on the offset
  }
}
