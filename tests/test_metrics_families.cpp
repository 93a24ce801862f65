// aero2d's metric families as a pure function of a snapshot (metrics_families.hpp), without a daemon: the
// re-binning of the loop's 1-µs wake-up histogram into Prometheus buckets with known samples, and the fault
// series for a latched fault, serialized by prometheus-cpp's text serializer and read back with the test's
// parser of the exposition format.
#include <prometheus/text_serializer.h>

#include <catch2/catch.hpp>

#include "aero2/daemon/metrics_families.hpp"
#include "prometheus_text_parser.hpp"

using namespace aero2::daemon;
namespace prom = aero2::test::prom;

TEST_CASE("the wake-up histogram is re-binned into cumulative Prometheus buckets", "[metrics]") {
  aero2::rt::TimingHistogram h(1000, 20000);  // the loop's: 1-µs buckets to 20 ms
  // 3 µs, 9.5 µs, exactly 10 µs, 150 µs, 2.5 ms, and 25 ms (beyond the histogram: overflow).
  for (const std::int64_t ns : {3000, 9500, 10000, 150000, 2500000, 25000000}) h.record(ns);
  const auto b = latency_buckets(h, {5, 10, 20, 200, 2000});
  REQUIRE(b.upper_bounds_s == std::vector<double>{5e-6, 1e-5, 2e-5, 2e-4, 2e-3});
  // Below each bound; 10.000 µs is in the bucket [10, 11) µs, so not below 10 µs.
  CHECK(b.cumulative == std::vector<std::uint64_t>{1, 2, 3, 4, 4});
  CHECK(b.count == 6);  // the overflow counts in +Inf and _count
  CHECK(b.sum_s == Approx((3000 + 9500 + 10000 + 150000 + 2500000 + 25000000) * 1e-9).epsilon(1e-9));
}

TEST_CASE("the metric families of a latched fault serialize to a valid exposition", "[metrics]") {
  MetricsSample m;
  auto& st = m.status;
  st.controllers = {"lqi", "mpc"};
  st.fallbacks = {0, 7};
  st.conditions = {"", ""};
  st.safety_interventions = {0, 42};
  st.backend = "aero2";
  st.physical = true;
  st.latched = true;
  st.latched_fault = {
      {"code", "over_current"}, {"message", "motor 0: 2.1 A"}, {"at", "2026-12-15T12:00:00Z"}};
  st.latest.sample.state = aero2::rt::LoopState::faulted;
  st.latest.sample.controller_slot = 1;
  st.latest.sample.pitch_rad = 0.1;
  st.latest.sample.tick = 1234;
  st.latest.sample.select_refusals = 5;
  st.latest.sample.motor_current_a = {2.1, 0.2};
  st.overruns = 3;
  st.period_s = 0.002;
  m.faults_by_cause = {{"over_current", 2}, {"pitch_limit", 1}};
  aero2::rt::TimingHistogram h(1000, 20000);
  for (int i = 0; i < 10; ++i) h.record(40000 + i * 1000);
  m.wakeup = latency_buckets(h, std::vector<double>(kWakeupBucketsUs.begin(), kWakeupBucketsUs.end()));

  const std::string text =
      prometheus::TextSerializer().Serialize(metric_families(m, {"0.1.0", "0123456789ab"}));
  const auto e = prom::parse(text);
  prom::validate(e);
  CHECK(e.value("aero2_fault", {{"cause", "over_current"}}) == 1.0);
  CHECK(e.find("aero2_fault").size() == 1);
  CHECK(e.value("aero2_faults_total", {{"cause", "over_current"}}) == 2.0);
  CHECK(e.value("aero2_faults_total", {{"cause", "pitch_limit"}}) == 1.0);
  CHECK(e.value("aero2_fault_latched") == 1.0);
  CHECK(e.value("aero2_state", {{"state", "faulted"}}) == 1.0);
  CHECK(e.value("aero2_state", {{"state", "armed"}}) == 0.0);
  CHECK(e.value("aero2_controller_active", {{"controller", "mpc"}}) == 1.0);
  CHECK(e.value("aero2_controller_fallbacks_total", {{"controller", "mpc"}}) == 7.0);
  CHECK(e.value("aero2_backend_info", {{"backend", "aero2"}, {"physical", "true"}}) == 1.0);
  CHECK(e.value("aero2_pitch_degrees") == Approx(0.1 * 180.0 / M_PI));
  CHECK(e.value("aero2_motor_current_amperes", {{"motor", "0"}}) == 2.1);
  CHECK(e.value("aero2_loop_tick") == 1234.0);
  CHECK(e.value("aero2_select_refusals_total") == 5.0);
  CHECK(e.value("aero2_safety_interventions_total", {{"controller", "mpc"}}) == 42.0);
  CHECK(e.value("aero2_safety_interventions_total", {{"controller", "lqi"}}) == 0.0);
  CHECK(e.value("aero2_loop_overruns_total") == 3.0);
  CHECK(e.value("aero2_build_info", {{"version", "0.1.0"}, {"git", "0123456789ab"}}) == 1.0);
  // 40..49 µs: none below 20 µs, all below 50 µs; +Inf added by the serializer equals _count.
  CHECK(e.value("aero2_loop_wakeup_latency_seconds_bucket", {{"le", "2e-05"}}) == 0.0);
  CHECK(e.value("aero2_loop_wakeup_latency_seconds_bucket", {{"le", "5e-05"}}) == 10.0);
  CHECK(e.value("aero2_loop_wakeup_latency_seconds_bucket", {{"le", "+Inf"}}) == 10.0);
  CHECK(e.value("aero2_loop_wakeup_latency_seconds_count") == 10.0);

  // No fault: the aero2_fault family stays, without a series.
  st.latched = false;
  st.latest.sample.state = aero2::rt::LoopState::armed;
  const auto quiet = prom::parse(prometheus::TextSerializer().Serialize(metric_families(m, {"0.1.0", "x"})));
  prom::validate(quiet);
  CHECK(quiet.find("aero2_fault").empty());
  CHECK(quiet.families.count("aero2_fault") == 1);
}
