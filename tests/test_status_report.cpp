// aero2d's status as a pure function of a snapshot (daemon/include/aero2/daemon/status_report.hpp), and
// aero2ctl's readable rendering of it (reply_text.hpp): no loop, no daemon.
#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>

#include "aero2/daemon/loop_supervisor.hpp"
#include "aero2/daemon/reply_text.hpp"
#include "aero2/daemon/status_report.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

daemon::StatusSnapshot armed_snapshot() {
  daemon::StatusSnapshot s;
  s.latest.sample.pitch_rad = 9.98 * kDeg;
  s.latest.sample.reference_rad = 10.0 * kDeg;
  s.latest.sample.truth_pitch_rad = 10.01 * kDeg;
  s.latest.sample.voltage = 2.07;
  s.latest.sample.controller_voltage = 2.5;
  s.latest.sample.controller_slot = 1;
  s.latest.sample.state = rt::LoopState::armed;
  s.latest.sample.time_s = 12.346;
  s.latest.sample.tick = 6173;
  s.controllers = {"lqi", "mpc"};
  s.fallbacks = {0, 3};
  s.unavailable_controllers = {"ppo: not configured"};
  s.backend = "sim";
  s.amplifiers = true;
  s.period_s = 0.002;
  s.ticks = 6170;
  s.overruns = 1;
  s.wakeup.p99_us = 180.0;
  s.wakeup.max_us = 950.2;
  s.profiles = {"paper_80s", "step_10"};
  s.profile = daemon::StatusSnapshot::Profile{"paper_80s", 2.3, 80.0, false};
  s.record.active = true;
  s.record.path = "/tmp/run1.csv";
  s.record.format = "csv";
  s.record.written = 6170;
  s.control_socket = "/run/aero2/aero2d.sock";
  s.clients = 1;
  return s;
}

}  // namespace

TEST_CASE("status is a function of the snapshot: units, names by slot, optional sections",
          "[daemon][status]") {
  auto s = armed_snapshot();
  const auto j = daemon::status_json(s);
  CHECK(j.at("ok") == true);
  CHECK(j.at("pitch_deg").get<double>() == Approx(9.98).margin(1e-12));
  CHECK(j.at("reference_deg").get<double>() == Approx(10.0).margin(1e-12));
  CHECK(j.at("truth_pitch_deg").get<double>() == Approx(10.01).margin(1e-12));
  CHECK(j.at("controller") == "mpc");  // the slot of the last tick
  CHECK(j.at("fallbacks") == nlohmann::json{{"lqi", 0}, {"mpc", 3}});
  CHECK(j.at("unavailable_controllers") == nlohmann::json{"ppo: not configured"});
  CHECK(j.at("state") == "armed");
  CHECK(j.at("fault").is_null());
  CHECK(j.at("profile").at("duration_s") == 80.0);
  CHECK(j.at("loop").at("period_us").get<double>() == Approx(2000.0));
  CHECK(j.at("telemetry") == nlohmann::json{{"enabled", false}});
  CHECK(j.at("record").at("path") == "/tmp/run1.csv");
  CHECK(j.at("rt").at("cpu").is_null());
  CHECK(daemon::status_line(s) ==
        "armed mpc pitch 9.98 deg ref 10.00 deg u 2.07 V | p99 180 us max 950 us overruns 1");

  // On hardware there is no truth; without a profile the reference is constant; telemetry enabled.
  s.latest.sample.truth_pitch_rad = std::nan("");
  s.profile.reset();
  s.unavailable_controllers.clear();
  s.telemetry = daemon::StatusSnapshot::Telemetry{"127.0.0.1:9870", "127.0.0.1:41234", 2, {10, 1, 9, 0, 0}};
  s.setup.problems = {"SCHED_FIFO priority 80 refused"};
  const auto h = daemon::status_json(s);
  CHECK_FALSE(h.contains("truth_pitch_deg"));
  CHECK_FALSE(h.contains("unavailable_controllers"));
  CHECK(h.at("profile").is_null());
  CHECK(h.at("telemetry").at("queue_drops") == 1);
  CHECK(h.at("telemetry").at("decimation") == 2);
  CHECK(h.at("rt").at("degraded") == true);
  CHECK_THAT(daemon::status_line(s), Catch::EndsWith("| RT DEGRADED"));
}

TEST_CASE("status names the fault: latched first, then the ended loop's cause, then the tick's code",
          "[daemon][status]") {
  auto s = armed_snapshot();
  s.latest.sample.state = rt::LoopState::faulted;
  s.latest.sample.fault = hal::FaultCode::pitch_limit;
  CHECK(daemon::status_json(s).at("fault") == nlohmann::json{{"code", "pitch_limit"}});  // loop still running
  s.loop_finished = true;
  s.loop_fault_code = "pitch_limit";
  s.loop_fault_message = "pitch 61.0 deg beyond the soft limit";
  CHECK(daemon::status_json(s).at("fault") ==
        nlohmann::json{{"code", "pitch_limit"}, {"message", "pitch 61.0 deg beyond the soft limit"}});
  s.latched = true;
  s.latched_fault = {{"code", "device_error"}, {"message", "USB gone"}, {"at", "2026-12-15T08:00:00Z"}};
  const auto j = daemon::status_json(s);
  CHECK(j.at("fault") == s.latched_fault);
  CHECK(j.at("latched") == true);
}

TEST_CASE("aero2ctl's readable status and replies: aligned key: value lines with units", "[daemon][status]") {
  const auto status = daemon::status_json(armed_snapshot());
  const std::string text = daemon::status_text(status);
  INFO(text);
  CHECK_THAT(text, Catch::Contains("state:           armed\n"));
  CHECK_THAT(text, Catch::Contains("pitch:           9.98 deg\n"));
  CHECK_THAT(text, Catch::Contains("voltage:         2.07 V (controller 2.50 V)\n"));
  CHECK_THAT(text, Catch::Contains("controller:      mpc (selectable: lqi, mpc)\n"));
  CHECK_THAT(text, Catch::Contains("profile:         paper_80s 2.3 / 80 s\n"));
  CHECK_THAT(text, Catch::Contains("recording:       /tmp/run1.csv (csv), 6170 written, 0 lost\n"));
  CHECK_THAT(text, Catch::Contains("fault:           none\n"));

  CHECK(daemon::reply_text({{"ok", true}, {"reference_deg", 10}, {"applied", true}}) ==
        "applied:   yes\nreference: 10 deg\n");  // keys in JSON object order
  CHECK(daemon::reply_text(
            {{"ok", true}, {"profile", "paper_80s"}, {"duration_s", 80.0}, {"applied", false}}) ==
        "applied:  no\nduration: 80 s\nprofile:  paper_80s\n");
  CHECK(daemon::reply_text({{"ok", true}, {"id", 3}}) == "ok\n");
  CHECK(daemon::reply_text({{"ok", false}, {"error", "too many clients"}}) == "error: too many clients\n");
}

TEST_CASE("the loop supervisor feeds the watchdog only while the heartbeat advances, or while held",
          "[daemon][supervisor]") {
  using namespace std::chrono;
  using daemon::LoopSupervisor;
  const auto t0 = LoopSupervisor::Clock::time_point{} + hours(1);
  LoopSupervisor sup(milliseconds(400), t0);  // fed every 100 ms
  CHECK(sup.poll_interval() == milliseconds(50));
  CHECK(LoopSupervisor(microseconds(0), t0).poll_interval() == milliseconds(100));

  auto a = sup.observe(t0 + milliseconds(50), 25, false);
  CHECK_FALSE(a.feed_watchdog);  // not yet a quarter of the interval
  a = sup.observe(t0 + milliseconds(100), 50, false);
  CHECK(a.feed_watchdog);
  // The heartbeat stops: no more pings; one stall report once 500 ms have passed without one.
  a = sup.observe(t0 + milliseconds(300), 50, false);
  CHECK_FALSE(a.feed_watchdog);
  CHECK_FALSE(a.report_stall);
  a = sup.observe(t0 + milliseconds(700), 50, false);
  CHECK(a.report_stall);
  CHECK_FALSE(sup.observe(t0 + milliseconds(900), 50, false).report_stall);  // once
  CHECK(sup.observe(t0 + milliseconds(1000), 50, false).publish_status);
  // Held (a latched fault, commissioning): healthy without a heartbeat.
  CHECK(sup.observe(t0 + milliseconds(1100), 50, true).feed_watchdog);
  CHECK_FALSE(sup.feed_while_busy(t0 + milliseconds(1300), false));
  CHECK(sup.feed_while_busy(t0 + milliseconds(1300), true));
  // A stop the loop thread does not take within 1 s is overdue.
  sup.stop_sent(t0 + seconds(2));
  CHECK_FALSE(sup.stop_overdue(t0 + milliseconds(2900)));
  CHECK(sup.stop_overdue(t0 + milliseconds(3001)));
}

TEST_CASE("status names a controller's degraded condition (an external process that died)",
          "[daemon][status]") {
  auto s = armed_snapshot();
  s.conditions = {"", ""};
  CHECK(daemon::status_json(s).at("conditions") == nlohmann::json::object());  // all well: empty
  s.conditions = {"", "controller process disconnected (it exited or closed the socket)"};
  const auto j = daemon::status_json(s);
  CHECK(j.at("conditions") ==
        nlohmann::json{{"mpc", "controller process disconnected (it exited or closed the socket)"}});
  // aero2ctl's readable status shows it as its own line.
  CHECK_THAT(daemon::status_text(j), Catch::Contains("controller process disconnected"));
}
