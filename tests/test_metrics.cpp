// The evaluation metrics on hand-built signals with known answers.
#include <catch2/catch.hpp>
#include <cmath>
#include <vector>

#include "aero2/eval/metrics.hpp"

using namespace aero2::eval;

namespace {
struct Signal {
  std::vector<double> t, y, u;
};
// 10 s at 0, then a linear ramp from 0 to `final` over ramp_s, then constant; u = 2 with a ±1 square wave at
// the end.
Signal ramp_step(double final, double ramp_s, double overshoot_to = NAN) {
  Signal s;
  for (int k = 0; k <= 70000; ++k) {
    const double t = k * 0.001;
    double y = 0.0;
    if (t >= 10.0) y = std::min(1.0, (t - 10.0) / ramp_s) * final;
    if (!std::isnan(overshoot_to) && t >= 10.0 + ramp_s && t < 10.0 + ramp_s + 0.5) y = overshoot_to;
    s.t.push_back(t);
    s.y.push_back(y);
    s.u.push_back(2.0 + ((k / 10) % 2 == 0 ? 1.0 : -1.0));
  }
  return s;
}
}  // namespace

TEST_CASE("mean absolute error of known signals", "[metrics]") {
  const std::vector<double> y{1.0, -1.0, 3.0, 0.0};
  const std::vector<double> r{0.0, 0.0, 1.0, 2.0};
  CHECK(mean_abs_error(y, r) == Approx((1.0 + 1.0 + 2.0 + 2.0) / 4.0));
}

TEST_CASE("rise time of a linear ramp is 80 % of the ramp", "[metrics]") {
  const auto s = ramp_step(20.0, 2.0);
  const auto m = step_metrics(s.t, s.y, s.u, 20.0, 10.0);
  CHECK(m.y_final == Approx(20.0));
  CHECK(m.steady_state_error == Approx(0.0).margin(1e-12));
  CHECK(m.rise_time_s == Approx(1.6).margin(0.002));  // 10 % at 0.2 s, 90 % at 1.8 s
  CHECK(m.overshoot_pct == 0.0);
  CHECK(m.steady_voltage_std == Approx(1.0));  // ±1 square wave
}

TEST_CASE("overshoot and steady-state error, positive and negative steps", "[metrics]") {
  const auto up = ramp_step(9.5, 1.0, 11.0);
  const auto mu = step_metrics(up.t, up.y, up.u, 10.0, 10.0);
  CHECK(mu.steady_state_error == Approx(0.5));
  CHECK(mu.overshoot_pct == Approx((11.0 - 9.5) / 9.5 * 100.0));
  const auto down = ramp_step(-9.5, 1.0, -11.0);
  const auto md = step_metrics(down.t, down.y, down.u, -10.0, 10.0);
  CHECK(md.steady_state_error == Approx(-0.5));
  CHECK(md.overshoot_pct ==
        Approx((11.0 - 9.5) / 9.5 * 100.0));  // positive for overshoot in either direction
  CHECK(md.rise_time_s == Approx(0.8).margin(0.002));
}

TEST_CASE("undershoot in the other direction is not overshoot", "[metrics]") {
  auto s = ramp_step(10.0, 1.0);
  for (std::size_t i = 0; i < s.t.size(); ++i) {
    if (s.t[i] > 10.0 && s.t[i] < 10.2) s.y[i] = -3.0;  // initial wrong-way dip
  }
  const auto m = step_metrics(s.t, s.y, s.u, 10.0, 10.0);
  CHECK(m.overshoot_pct == 0.0);
}

TEST_CASE("percentiles use nearest rank", "[metrics]") {
  std::vector<double> v;
  for (int i = 1; i <= 1000; ++i) v.push_back(i);
  const auto p = percentiles(v);
  CHECK(p.p50 == 500.0);
  CHECK(p.p99 == 990.0);
  CHECK(p.max == 1000.0);
  CHECK(p.mean == Approx(500.5));
  CHECK(percentiles({}).count == 0);
}
