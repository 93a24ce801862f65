// rt::ReferenceProfile's segments (hold, ramp, sine, chirp), its O(log n) lookup and the set points the limit
// tools read (docs/evaluation.md, "Reference profiles from files").
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>
#include <numbers>
#include <vector>

#include "aero2/rt/paper_profiles.hpp"
#include "aero2/rt/reference_profile.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// The lookup before segments had kinds (a linear scan of the holds): the paper's values must not move.
double old_value_at(const rt::ReferenceProfile& p, double t) {
  double end = 0.0;
  for (const auto& s : p.segments()) {
    end += s.duration_s;
    if (t < end) return s.reference_rad;
  }
  return p.segments().back().reference_rad;
}

double central_difference(const rt::ReferenceProfile& p, double t, double h = 1e-6) {
  return (p.value_at(t + h) - p.value_at(t - h)) / (2.0 * h);
}

}  // namespace

TEST_CASE("Hold profiles give the values of the old linear scan, bit for bit", "[rt][profile]") {
  for (const auto& p : rt::paper_profiles()) {
    REQUIRE(p.piecewise_constant());
    std::size_t differ = 0;
    // Every 2-ms tick of the run (the times the loop asks), and the edges and beyond.
    const auto ticks = static_cast<long>(std::llround(p.duration_s() / 0.002));
    for (long k = 0; k <= ticks + 10; ++k) {
      const double t = static_cast<double>(k) * 0.002;
      if (p.value_at(t) != old_value_at(p, t)) ++differ;
    }
    for (const double t :
         {-1.0, 0.0, 9.999999, 10.0, 10.000001, 1e9, std::numeric_limits<double>::quiet_NaN(),
          std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity()}) {
      if (p.value_at(t) != old_value_at(p, t)) ++differ;
    }
    INFO(p.name());
    CHECK(differ == 0);
  }
}

TEST_CASE("A ramp is a straight line between its ends and holds its end after the profile", "[rt][profile]") {
  const rt::ReferenceProfile p(
      "ramp", {rt::ReferenceSegment::hold(1.0, 0.0), rt::ReferenceSegment::ramp(2.0, 0.0, 20.0 * kDeg),
               rt::ReferenceSegment::ramp(4.0, 20.0 * kDeg, -20.0 * kDeg)});
  CHECK_FALSE(p.piecewise_constant());
  CHECK(p.duration_s() == 7.0);
  CHECK(p.value_at(0.5) == 0.0);
  CHECK(p.value_at(2.0) == Approx(10.0 * kDeg).margin(1e-15));
  CHECK(p.value_at(3.0) == Approx(20.0 * kDeg).margin(1e-15));
  CHECK(p.value_at(5.0) == Approx(0.0).margin(1e-15));
  CHECK(p.value_at(100.0) == Approx(-20.0 * kDeg).margin(1e-15));
  CHECK(p.rate_at(2.0) == Approx(10.0 * kDeg).margin(1e-15));
  CHECK(p.rate_at(4.0) == Approx(-10.0 * kDeg).margin(1e-15));
  CHECK(p.rate_at(0.5) == 0.0);
  CHECK(p.rate_at(100.0) == 0.0);
  CHECK_THROWS_AS(p.set_point_changes(), std::logic_error);
}

TEST_CASE("A sine oscillates around its offset and its rate is the derivative", "[rt][profile]") {
  // 0.25 Hz, ±20°, around 5°: the value at a quarter period is the crest.
  const rt::ReferenceProfile p("sine", {rt::ReferenceSegment::sine(8.0, 5.0 * kDeg, 20.0 * kDeg, 0.25)});
  CHECK(p.value_at(0.0) == Approx(5.0 * kDeg).margin(1e-15));
  CHECK(p.value_at(1.0) == Approx(25.0 * kDeg).margin(1e-14));
  CHECK(p.value_at(3.0) == Approx(-15.0 * kDeg).margin(1e-14));
  CHECK(p.value_at(8.0) == Approx(5.0 * kDeg).margin(1e-14));
  for (const double t : {0.3, 1.7, 2.9, 6.1})
    CHECK(p.rate_at(t) == Approx(central_difference(p, t)).margin(1e-7));
  CHECK(p.rate_at(0.0) == Approx(20.0 * kDeg * 2.0 * std::numbers::pi * 0.25).margin(1e-12));
}

TEST_CASE("A chirp's phase is the integral of its linear or exponential frequency sweep", "[rt][profile]") {
  constexpr double T = 40.0, f0 = 0.05, f1 = 1.0, A = 10.0 * kDeg;
  for (const bool exponential : {false, true}) {
    INFO((exponential ? "exponential" : "linear"));
    const rt::ReferenceProfile p("chirp", {rt::ReferenceSegment::chirp(T, 0.0, A, f0, f1, exponential)});
    // Instantaneous frequency at τ: f0 + (f1 − f0)τ/T or f0·(f1/f0)^(τ/T). Over a short window around τ the
    // chirp is a sine of that frequency: its rate's amplitude there is 2π·f·A.
    for (const double tau : {1.0, 20.0, 39.0}) {
      const double f = exponential ? f0 * std::pow(f1 / f0, tau / T) : f0 + (f1 - f0) * tau / T;
      const double r = p.value_at(tau) / A, v = p.rate_at(tau) / (2.0 * std::numbers::pi * f * A);
      CHECK(r * r + v * v == Approx(1.0).margin(1e-9));
      CHECK(p.rate_at(tau) == Approx(central_difference(p, tau)).margin(1e-6));
    }
    // The total phase: 2π·T·(f0 + f1)/2 linear, 2π·T·(f1 − f0)/ln(f1/f0) exponential.
    const double phase = exponential ? 2.0 * std::numbers::pi * T * (f1 - f0) / std::log(f1 / f0)
                                     : 2.0 * std::numbers::pi * T * (f0 + f1) / 2.0;
    CHECK(p.value_at(T) == Approx(A * std::sin(phase)).margin(1e-12));
    CHECK(p.value_at(0.0) == 0.0);
  }
  // Equal frequencies: the exponential chirp is the sine.
  const rt::ReferenceProfile c("flat", {rt::ReferenceSegment::chirp(4.0, 0.0, A, 0.5, 0.5, true)});
  const rt::ReferenceProfile s("sine", {rt::ReferenceSegment::sine(4.0, 0.0, A, 0.5)});
  CHECK(c.value_at(1.3) == Approx(s.value_at(1.3)).margin(1e-15));
}

TEST_CASE("Set-point changes of a step profile: times, values and the hold up to the next change",
          "[rt][profile]") {
  const auto paper = rt::ReferenceProfile::paper_80s().set_point_changes();
  REQUIRE(paper.size() == 7);
  CHECK(paper[0].time_s == 10.0);
  CHECK(paper[0].from_rad == 0.0);
  CHECK(paper[0].to_rad == 5.0 * kDeg);
  CHECK(paper[6].time_s == 70.0);
  CHECK(paper[6].to_rad == 0.0);
  CHECK(paper[6].hold_s == 10.0);
  // Adjacent holds of one value are one set point.
  const rt::ReferenceProfile p("merged", {{2.0, 0.0}, {1.0, 0.1}, {3.0, 0.1}, {1.0, 0.0}, {1.0, 0.0}});
  const auto c = p.set_point_changes();
  REQUIRE(c.size() == 2);
  CHECK(c[0].time_s == 2.0);
  CHECK(c[0].hold_s == 4.0);
  CHECK(c[1].time_s == 6.0);
  CHECK(c[1].hold_s == 2.0);
}

TEST_CASE("A long sampled profile is looked up by bisection, exactly at the samples", "[rt][profile]") {
  // 100,000 ramps (a 2-ms CSV of 200 s): each sample's value comes back at its time.
  std::vector<rt::ReferenceSegment> segs;
  const auto r = [](std::size_t i) { return 0.5 * std::sin(0.001 * static_cast<double>(i)); };
  for (std::size_t i = 0; i < 100'000; ++i) segs.push_back(rt::ReferenceSegment::ramp(0.002, r(i), r(i + 1)));
  const rt::ReferenceProfile p("csv", std::move(segs));
  std::size_t off = 0;
  for (std::size_t i = 0; i < 100'000; i += 7) {
    if (std::abs(p.value_at(p.segment_start_s(i)) - r(i)) > 1e-12) ++off;
    // Halfway between two samples: their mean (linear interpolation).
    if (std::abs(p.value_at(p.segment_start_s(i) + 0.001) - 0.5 * (r(i) + r(i + 1))) > 1e-12) ++off;
  }
  CHECK(off == 0);
  std::vector<double> horizon(5);
  p.sample(1.0, 0.002, horizon);
  for (std::size_t k = 0; k < horizon.size(); ++k) CHECK(horizon[k] == p.value_at(1.0 + 0.002 * k));
}

TEST_CASE("A profile refuses what it cannot hold or evaluate", "[rt][profile]") {
  using S = rt::ReferenceSegment;
  CHECK_THROWS_AS(rt::ReferenceProfile("e", {}), std::invalid_argument);
  CHECK_THROWS_AS(rt::ReferenceProfile("d", {{0.0, 0.0}}), std::invalid_argument);
  CHECK_THROWS_AS(rt::ReferenceProfile("n", {{1.0, std::nan("")}}), std::invalid_argument);
  // A profile built in code may last longer than a file may (an hour-long constant: tests/test_aero2_io.cpp).
  CHECK(rt::ReferenceProfile::constant(0.0, 1000.0).duration_s() == 1000.0);
  CHECK_THROWS_AS(rt::ReferenceProfile("c", {S::chirp(10.0, 0.0, 0.1, 0.05, 0.0)}), std::invalid_argument);
  CHECK_THROWS_AS(rt::ReferenceProfile("c", {S::chirp(10.0, 0.0, 0.1, -1.0, 1.0, true)}),
                  std::invalid_argument);
  std::vector<S> many(rt::ReferenceProfile::kMaxSegments + 1, S::hold(1e-3, 0.0));
  CHECK_THROWS_AS(rt::ReferenceProfile("m", std::move(many)), std::invalid_argument);
}
