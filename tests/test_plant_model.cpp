// The simulated plant against facts that do not depend on its code: the analytic solution of its
// linearisation, energy conservation without damping, equilibria, quantisation, saturation, stops.
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "aero2/sim/plant_model.hpp"

using aero2::sim::PlantParams;
using aero2::sim::PlantState;
using aero2::sim::SimPlant;

namespace {
constexpr double kPi = std::numbers::pi;
constexpr double kDeg = kPi / 180.0;
}  // namespace

TEST_CASE("small-angle free response matches the analytic solution of the linearisation", "[plant]") {
  PlantParams p;
  SimPlant plant(p);
  const double theta0 = 0.05 * kDeg;
  plant.reset(PlantState{theta0, 0.0});
  // Underdamped: θ(t) = θ0·e^{−ζωn t}(cos ωd t + ζωn/ωd sin ωd t).
  const double wn = std::sqrt(p.model.gravity);
  const double zeta = p.model.damping / (2.0 * wn);
  const double wd = wn * std::sqrt(1.0 - zeta * zeta);
  double max_err = 0.0;
  for (int k = 1; k <= 10000; ++k) {  // 20 s in 2 ms steps
    plant.advance(0.0, 0.002);
    const double t = k * 0.002;
    const double exact =
        theta0 * std::exp(-zeta * wn * t) * (std::cos(wd * t) + zeta * wn / wd * std::sin(wd * t));
    max_err = std::max(max_err, std::abs(plant.state().pitch_rad - exact));
  }
  // The nonlinear pendulum's frequency is lower by ≈ θ0²/16 (relative), so the phase drifts by θ0²/16·ωn·t
  // and the deviation from the linear solution is at most about θ0·θ0²/16·ωn·t (≈ 6e-10 rad here); RK4's own
  // error at 1-ms sub-steps is orders of magnitude below. Twice that bound must hold.
  const double bound = 2.0 * theta0 * theta0 * theta0 / 16.0 * wn * 20.0;
  CHECK(max_err < bound);
}

TEST_CASE("constant voltage step response converges to the linear steady state at small angles", "[plant]") {
  PlantParams p;
  p.model.damping = 2.0;  // well damped so it settles in the simulated time
  SimPlant plant(p);
  plant.reset(PlantState{});
  const double u = 0.1;
  for (int k = 0; k < 30000; ++k) plant.advance(u, 0.002);
  const double expected = std::asin(p.model.input_gain * u / p.model.gravity);
  CHECK(plant.state().pitch_rad == Approx(expected).epsilon(1e-6));
  CHECK(std::abs(plant.state().rate_rad_s) < 1e-8);
}

TEST_CASE("without damping the pendulum conserves energy at large angles", "[plant]") {
  PlantParams p;
  p.model.damping = 0.0;
  SimPlant plant(p);
  const double theta0 = 50.0 * kDeg;
  plant.reset(PlantState{theta0, 0.0});
  auto energy = [&](const PlantState& s) {
    return 0.5 * s.rate_rad_s * s.rate_rad_s + p.model.gravity * (1.0 - std::cos(s.pitch_rad));
  };
  const double e0 = energy(plant.state());
  double max_rel = 0.0;
  for (int k = 0; k < 30000; ++k) {
    plant.advance(0.0, 0.002);
    max_rel = std::max(max_rel, std::abs(energy(plant.state()) - e0) / e0);
  }
  CHECK(max_rel < 1e-9);
}

TEST_CASE("holding θ needs u_ss = gravity·sin θ / input_gain (7.7 V at 40°)", "[plant]") {
  PlantParams p;
  SimPlant plant(p);
  const double theta = 40.0 * kDeg;
  const double u_ss = p.model.gravity * std::sin(theta) / p.model.input_gain;
  CHECK(u_ss == Approx(7.71).margin(0.01));
  plant.reset(PlantState{theta, 0.0});
  for (int k = 0; k < 5000; ++k) plant.advance(u_ss, 0.002);
  CHECK(plant.state().pitch_rad == Approx(theta).margin(1e-9));
}

TEST_CASE("imbalance moves the 0 V rest position", "[plant]") {
  PlantParams p;
  p.imbalance = 0.1;
  p.model.damping = 3.0;
  SimPlant plant(p);
  plant.reset(PlantState{});
  for (int k = 0; k < 60000; ++k) plant.advance(0.0, 0.002);  // 120 s: slowest mode e^{−0.3 t} has decayed
  CHECK(plant.state().pitch_rad == Approx(std::asin(0.1 / p.model.gravity)).epsilon(1e-6));
}

TEST_CASE("voltage saturates at the amplifier limit and the dead-zone removes small thrust", "[plant]") {
  PlantParams p;
  p.dead_zone_v = 1.0;
  SimPlant plant(p);
  CHECK(plant.saturate(100.0) == 24.0);
  CHECK(plant.saturate(-100.0) == -24.0);
  CHECK(plant.thrust_voltage(0.5) == 0.0);
  CHECK(plant.thrust_voltage(-0.99) == 0.0);
  CHECK(plant.thrust_voltage(3.0) == Approx(2.0));
  CHECK(plant.thrust_voltage(-30.0) == Approx(-23.0));
  // Saturation changes the motion: 30 V commanded moves like 24 V.
  SimPlant a(PlantParams{});
  SimPlant b(PlantParams{});
  a.advance(30.0, 0.5);
  b.advance(24.0, 0.5);
  CHECK(a.state().pitch_rad == b.state().pitch_rad);
}

TEST_CASE("encoder quantisation: counts truncate to the resolution", "[plant][quantisation]") {
  for (int cpr : {2048, 2880}) {
    PlantParams p;
    p.encoder_counts_per_rev = cpr;
    SimPlant plant(p);
    const double res = 2.0 * kPi / cpr;
    for (double theta :
         {0.0, 0.4 * res, 0.999 * res, 1.001 * res, 10.5 * res, -0.5 * res, -10.2 * res, 0.7}) {
      plant.reset(PlantState{theta, 0.0});
      const auto c = plant.encoder_counts();
      CHECK(c == static_cast<std::int32_t>(std::floor(theta / res)));
      const double measured = plant.counts_to_rad(c);
      CHECK(measured <= theta + 1e-15);
      CHECK(theta - measured < res);
    }
  }
  PlantParams p;
  SimPlant plant(p);
  CHECK(2.0 * kPi / 2048 / kDeg == Approx(0.17578).epsilon(1e-4));  // the paper's ≈0.18°
}

TEST_CASE("measurement noise is reproducible for a seed and has the configured spread", "[plant]") {
  PlantParams p;
  p.noise_std_rad = 0.01;
  p.encoder_counts_per_rev = 1 << 22;  // fine quantisation so the noise dominates
  SimPlant a(p);
  SimPlant b(p);
  a.reset(PlantState{});
  b.reset(PlantState{});
  double sum2 = 0.0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const auto ca = a.encoder_counts();
    CHECK(ca == b.encoder_counts());
    const double x = a.counts_to_rad(ca);
    sum2 += x * x;
  }
  CHECK(std::sqrt(sum2 / n) == Approx(0.01).epsilon(0.03));  // 3 % ≈ 4σ of the estimator at n = 20000
}

TEST_CASE("mechanical stops hold the beam inside the configured range", "[plant]") {
  PlantParams p;
  SimPlant plant(p);
  plant.reset(PlantState{});
  double max_pitch = 0.0;
  for (int k = 0; k < 5000; ++k) {
    plant.advance(24.0, 0.002);
    max_pitch = std::max(max_pitch, plant.state().pitch_rad);
  }
  CHECK(max_pitch <= p.stop_max_rad);
  CHECK(max_pitch == Approx(p.stop_max_rad));
}

TEST_CASE("sub-stepping: one 20 ms advance equals ten 2 ms advances", "[plant]") {
  PlantParams p;
  SimPlant a(p);
  SimPlant b(p);
  a.reset(PlantState{0.3, 0.1});
  b.reset(PlantState{0.3, 0.1});
  a.advance(5.0, 0.02);
  for (int i = 0; i < 10; ++i) b.advance(5.0, 0.002);
  CHECK(a.state().pitch_rad == Approx(b.state().pitch_rad).margin(1e-12));
  CHECK(a.time() == Approx(0.02));
}
