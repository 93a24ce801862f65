#include <catch2/catch.hpp>
#include <numbers>

#include "aero2/controllers/linear_design.hpp"
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/system/system_config.hpp"

TEST_CASE("LQI gain matches the reference for the paper's weights within 0.5 %", "[lqi]") {
  aero2::ctl::LqiParams p;
  aero2::ctl::LqiController c(p);
  const auto& k = c.gain();
  CHECK(k(0) == Approx(248.17).epsilon(0.005));
  CHECK(k(1) == Approx(90.25).epsilon(0.005));
  CHECK(k(2) == Approx(-316.23).epsilon(0.005));
}
