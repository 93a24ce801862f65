// Closed-loop behaviour of LQI on the default simulated plant: the paper's protocol, asserted against the
// issue's acceptance bands (which bracket the paper's bench numbers).
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>

#include "aero2/eval/evaluation.hpp"
#include "aero2/system/system_config.hpp"

TEST_CASE("LQI on the default simulated plant meets the paper's bands", "[lqi][closed_loop]") {
  const auto config = aero2::config::load_system_config(AERO2_SOURCE_DIR "/configs/sim.yaml");
  const auto results = aero2::eval::evaluate(config, {"lqi"});
  REQUIRE(results.size() == 1);
  const auto& ev = results.front();
  REQUIRE_FALSE(ev.faulted);
  double mp = 0.0, tr = 0.0, e = 0.0;
  for (const auto& m : ev.step_metrics) {
    std::printf("target %+5.0f: e=%+.3f Mp=%.2f tr=%.3f ustd=%.3f\n", m.target, m.steady_state_error,
                m.overshoot_pct, m.rise_time_s, m.steady_voltage_std);
    mp += m.overshoot_pct / 8.0;
    tr += m.rise_time_s / 8.0;
    e += std::abs(m.steady_state_error) / 8.0;
    CHECK(m.steady_voltage_std <= 1.0);
  }
  std::printf("profile mae %.3f  mean Mp %.2f  mean tr %.3f  mean |e| %.3f\n", ev.profile_mean_abs_error_deg,
              mp, tr, e);
  CHECK(ev.profile_mean_abs_error_deg >= 2.6);
  CHECK(ev.profile_mean_abs_error_deg <= 3.2);
  CHECK(mp <= 6.0);
  CHECK(tr >= 0.8);
  CHECK(tr <= 1.1);
  CHECK(e <= 0.2);
}
