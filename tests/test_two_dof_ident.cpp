// The 2-DOF identification (ident/two_dof_fit.hpp, docs/two-dof.md "Identification"): random true plants the
// fit is not told, the coupling gains within 5 %; one motor's excitation only is reported as not determined.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>

#include "aero2/ident/two_dof_fit.hpp"

using namespace aero2;

namespace {

double rel(double fitted, double truth) {
  return std::abs(fitted - truth) / std::abs(truth);
}

// The plant's extremes over a record: the beam must stay off its stops (±62°).
double max_abs(const std::vector<double>& v) {
  double m = 0.0;
  for (double x : v) m = std::max(m, std::abs(x));
  return m;
}

}  // namespace

TEST_CASE("2-DOF fit finds the coupling gains of random plants within 5 %", "[two_dof][ident]") {
  std::mt19937_64 rng(2027);
  std::uniform_real_distribution<double> coupling(0.7, 1.3), damping(0.5, 2.0), pitch(0.9, 1.1);
  const sim::TwoDofModel nominal;
  const ident::TwoDofExperiment experiment = ident::default_two_dof_experiment();
  double worst_coupling = 0.0, worst_yaw_damping = 0.0, worst_pitch = 0.0;
  constexpr int kPlants = 6;
  for (int i = 0; i < kPlants; ++i) {
    sim::TwoDofPlantParams p;
    p.model.b_pp = nominal.b_pp * pitch(rng);
    p.model.b_py = nominal.b_py * coupling(rng);
    p.model.b_yp = nominal.b_yp * coupling(rng);
    p.model.b_yy = nominal.b_yy * coupling(rng);
    p.model.yaw_damping = nominal.yaw_damping * damping(rng);
    p.model.pitch_gravity = nominal.pitch_gravity * pitch(rng);
    p.model.pitch_damping = nominal.pitch_damping * pitch(rng);
    const bool noisy = i == kPlants - 1;  // the last plant also has encoder noise
    if (noisy) p.noise_std_rad = 0.1 * std::numbers::pi / 180.0;
    p.seed = 100 + static_cast<std::uint64_t>(i);
    sim::TwoDofPlant plant(p);
    const ident::TwoDofRecord rec = ident::run_two_dof_experiment(plant, experiment);
    REQUIRE(max_abs(rec.pitch_rad) < 0.6);  // < 34°: off the stops

    const ident::TwoDofFitResult f = ident::fit_two_dof(rec, ident::TwoDofFitOptions{});
    INFO("plant " << i << (noisy ? " (noise)" : "") << ": " << f.diagnosis);
    CHECK(f.determined);
    const double e_pp = rel(f.b_pp.value, p.model.b_pp), e_py = rel(f.b_py.value, p.model.b_py),
                 e_yp = rel(f.b_yp.value, p.model.b_yp), e_yy = rel(f.b_yy.value, p.model.b_yy);
    const double e_yd = rel(f.yaw_damping.value, p.model.yaw_damping);
    const double e_g = rel(f.pitch_gravity.value, p.model.pitch_gravity);
    const double e_pd = rel(f.pitch_damping.value, p.model.pitch_damping);
    std::printf(
        "plant %d%s: b_pp %+.2f%% b_py %+.2f%% b_yp %+.2f%% b_yy %+.2f%% yaw_damping %+.2f%% "
        "gravity %+.2f%% pitch_damping %+.2f%% | max |pitch| %.1f deg, corr %.2f, rel std %.2f %.2f %.2f "
        "%.2f %.2f %%\n",
        i, noisy ? " (noise)" : "", 100 * (f.b_pp.value / p.model.b_pp - 1),
        100 * (f.b_py.value / p.model.b_py - 1), 100 * (f.b_yp.value / p.model.b_yp - 1),
        100 * (f.b_yy.value / p.model.b_yy - 1), 100 * (f.yaw_damping.value / p.model.yaw_damping - 1),
        100 * (f.pitch_gravity.value / p.model.pitch_gravity - 1),
        100 * (f.pitch_damping.value / p.model.pitch_damping - 1),
        max_abs(rec.pitch_rad) * 180 / std::numbers::pi, f.input_correlation,
        100 * f.b_pp.std_error / f.b_pp.value, 100 * f.b_py.std_error / f.b_py.value,
        -100 * f.b_yp.std_error / f.b_yp.value, 100 * f.b_yy.std_error / f.b_yy.value,
        100 * f.yaw_damping.std_error / f.yaw_damping.value);
    CHECK(e_pp < 0.05);
    CHECK(e_py < 0.05);
    CHECK(e_yp < 0.05);
    CHECK(e_yy < 0.05);
    CHECK(e_yd < 0.10);
    CHECK(e_g < 0.05);  // reported, not judged by the fit; 1-DOF's job, but closed loop gets it to 2.5 %
    worst_coupling = std::max({worst_coupling, e_pp, e_py, e_yp, e_yy});
    worst_yaw_damping = std::max(worst_yaw_damping, e_yd);
    worst_pitch = std::max({worst_pitch, e_g, e_pd});
  }
  std::printf(
      "worst over %d plants: coupling gains %.2f%%, yaw damping %.2f%%, pitch gravity/damping %.2f%%\n",
      kPlants, 100 * worst_coupling, 100 * worst_yaw_damping, 100 * worst_pitch);
}

TEST_CASE("2-DOF fit with one motor excited says the couplings are not determined", "[two_dof][ident]") {
  sim::TwoDofPlantParams p;
  p.model.b_py *= 1.2;
  p.model.yaw_damping *= 1.5;
  sim::TwoDofPlant plant(p);
  ident::TwoDofExperiment experiment = ident::default_two_dof_experiment();
  experiment.yaw_rotor.amplitude_v = 0.0;  // only the pitch rotor excited; the yaw rotor is LQI's feedback
  const ident::TwoDofRecord rec = ident::run_two_dof_experiment(plant, experiment);
  const ident::TwoDofFitResult f = ident::fit_two_dof(rec, ident::TwoDofFitOptions{});
  std::printf(
      "one motor excited: corr %.3f, b_py %.4f ± %.4f (truth %.4f) vif pp %.1f py %.1f yp %.1f yy %.1f: %s\n",
      f.input_correlation, f.b_py.value, f.b_py.std_error, p.model.b_py, f.b_pp.vif, f.b_py.vif, f.b_yp.vif,
      f.b_yy.vif, f.diagnosis.c_str());
  CHECK_FALSE(f.determined);
  CHECK_FALSE(f.diagnosis.empty());
}

TEST_CASE("2-DOF fit with the plant's dead-zone known from the 1-DOF fit", "[two_dof][ident]") {
  sim::TwoDofPlantParams p;
  p.dead_zone_v = 0.4;
  p.model.b_yp *= 0.8;
  sim::TwoDofPlant plant(p);
  const ident::TwoDofRecord rec = ident::run_two_dof_experiment(plant, ident::default_two_dof_experiment());
  ident::TwoDofFitOptions with, without;
  with.dead_zone_v = 0.4;
  const ident::TwoDofFitResult f = ident::fit_two_dof(rec, with), g = ident::fit_two_dof(rec, without);
  std::printf(
      "dead-zone 0.4 V known: b_pp %+.2f%% b_py %+.2f%% b_yp %+.2f%% b_yy %+.2f%%; ignored: b_yp %+.2f%%\n",
      100 * (f.b_pp.value / p.model.b_pp - 1), 100 * (f.b_py.value / p.model.b_py - 1),
      100 * (f.b_yp.value / p.model.b_yp - 1), 100 * (f.b_yy.value / p.model.b_yy - 1),
      100 * (g.b_yp.value / p.model.b_yp - 1));
  CHECK(f.determined);
  CHECK(rel(f.b_pp.value, p.model.b_pp) < 0.05);
  CHECK(rel(f.b_py.value, p.model.b_py) < 0.05);
  CHECK(rel(f.b_yp.value, p.model.b_yp) < 0.05);
  CHECK(rel(f.b_yy.value, p.model.b_yy) < 0.05);
}

TEST_CASE("2-DOF fit refuses a record of unequal series", "[two_dof][ident]") {
  ident::TwoDofRecord rec;
  rec.pitch_rad.assign(5000, 0.0);
  rec.yaw_rad.assign(5000, 0.0);
  rec.v_pitch_rotor.assign(5000, 0.0);
  rec.v_yaw_rotor.assign(4999, 0.0);
  CHECK_THROWS_AS(ident::fit_two_dof(rec, ident::TwoDofFitOptions{}), std::invalid_argument);
  rec.v_yaw_rotor.assign(100, 0.0);
  rec.pitch_rad = rec.yaw_rad = rec.v_pitch_rotor = rec.v_yaw_rotor;
  CHECK_THROWS_AS(ident::fit_two_dof(rec, ident::TwoDofFitOptions{}), std::invalid_argument);
}
