// The aero2 backend (Quanser HIL through dlopen) tested against the emulated libhil: loading, sequencing,
// scaling, every trip with its text, the exit paths, and the paper's protocol compared with the sim backend.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <numbers>
#include <stdexcept>
#include <thread>

#include "aero2/config/config_node.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/hal/aero2_backend.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"

using namespace aero2;
using aero2::hil_test::all_zero;
using aero2::hil_test::check_safe_end;
using aero2::hil_test::check_safe_start;
using aero2::hil_test::find_event;
using aero2::hil_test::HilCall;
using aero2::hil_test::index_of_last;
using aero2::hil_test::safe_stop_delay;
using aero2::hil_test::ScopedEnv;
using aero2::hil_test::TempDir;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;
constexpr double kPeriod = 0.002;

config::SystemConfig load_bench(const TempDir& dir, const std::string& yaml) {
  return config::load_system_config(aero2::hil_test::write_file(dir / "bench.yaml", yaml));
}

// The configured controller on `backend` under the virtual clock, as eval::run_protocol_segment does for sim.
struct LoopRun {
  rt::VirtualRunResult result;
  std::string configure_error;
};

LoopRun run_on(const config::SystemConfig& cfg, hal::Backend& backend, const rt::ReferenceProfile& profile,
               std::uint64_t request_stop_at_tick = 0) {
  LoopRun run;
  auto ctrl = config::make_controller(cfg, cfg.controller);
  ctrl->prepare(ctl::ExecutionMode::virtual_clock);
  ctl::Controller* slots[] = {ctrl.get()};
  rt::ControlLoop loop(cfg.loop, backend, slots, 0);
  backend.configure();
  backend.activate();
  if (request_stop_at_tick == 0) {
    run.result = rt::run_virtual(loop, profile);
  } else {
    // What aero2d does on SIGTERM: a requested fault, applied at the next tick.
    loop.request_arm(true);
    for (std::uint64_t k = 0;; ++k) {
      if (k == request_stop_at_tick) loop.request_fault(hal::FaultCode::requested);
      const auto state = loop.tick(k, profile.value_at(static_cast<double>(k) * cfg.loop.base_period_s));
      run.result.samples.push_back(loop.last());
      if (state == rt::LoopState::faulted) {
        run.result.faulted = true;
        run.result.fault = loop.fault();
        break;
      }
    }
  }
  backend.deactivate();
  backend.cleanup();
  return run;
}

struct FaultRun {
  LoopRun run;
  std::vector<HilCall> calls;
};

// One profile run through the emulated libhil with the given emulator environment.
FaultRun run_emulated(const std::string& extra_aero2, std::vector<std::pair<std::string, std::string>> env,
                      const rt::ReferenceProfile& profile, std::uint64_t request_stop_at_tick = 0) {
  TempDir dir("hil");
  const auto cfg = load_bench(dir, aero2::hil_test::bench_yaml("aero2", extra_aero2));
  env.emplace_back("AERO2_HIL_EMU_LOG", (dir / "calls.log").string());
  env.emplace_back("AERO2_HIL_EMU_LOG_READS", "0");
  env.emplace_back("AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string());
  ScopedEnv scoped(env);
  FaultRun out;
  auto backend = config::make_backend(cfg);
  out.run = run_on(cfg, *backend, profile, request_stop_at_tick);
  out.calls = aero2::hil_test::read_call_log(dir / "calls.log");
  return out;
}

}  // namespace

TEST_CASE("aero2: the aero2 section parses, with its cross-checks", "[aero2][config]") {
  TempDir dir("cfg");
  SECTION("defaults, and a relative library path resolved against the file's folder") {
    const auto c = load_bench(
        dir, "backend: aero2\naero2:\n  library: lib/libhil.so\n  usb: {vid: \"11F5\", pid: 0x0a1b}\n");
    CHECK(c.aero2.library == (dir.path() / "lib/libhil.so").lexically_normal().string());
    CHECK(c.aero2.board_type == "quanser_aero2_usb");
    CHECK(c.aero2.identifier == "0");
    CHECK(c.aero2.pitch_counts_per_rev == 2880);
    CHECK(c.aero2.usb_check);
    CHECK(c.aero2.usb.vendor == 0x11f5);
    CHECK(c.aero2.usb.product == 0x0a1b);
    CHECK(c.aero2.motor_mode == hal::MotorMode::opposed);
  }
  SECTION("a bare library name is left to the dynamic loader") {
    const auto c = load_bench(dir, "aero2: {library: libhil.so}\n");
    CHECK(c.aero2.library == "libhil.so");
  }
  auto error_for = [&](const std::string& yaml) {
    try {
      (void)load_bench(dir, yaml);
    } catch (const config::ConfigError& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  CHECK_THAT(error_for("backend: aero2\naero2:\n  usb: {check: true}\n"), Catch::Contains("vid"));
  CHECK(error_for("backend: sim\naero2:\n  usb: {check: true}\n")
            .empty());  // only the selected backend needs ids
  CHECK_THAT(error_for("backend: aero2\naero2:\n  usb: {vid: 12g4, pid: 0001}\n"),
             Catch::Contains("aero2.usb.vid") && Catch::Contains("hex"));
  CHECK_THAT(error_for("aero2:\n  watchdog_timeout_ms: 3\n"), Catch::Contains("aero2.watchdog_timeout_ms"));
  CHECK_THAT(error_for("aero2:\n  current: {continuous_a: 1.0, peak_a: 0.5}\n"),
             Catch::Contains("aero2.current.peak_a"));
  CHECK_THAT(error_for("aero2:\n  one_dof_mode: both\n"), Catch::Contains("aero2.one_dof_mode"));
  CHECK_THAT(error_for("aero2:\n  led: {fault: [2, 0, 0]}\n"), Catch::Contains("aero2.led.fault"));
  CHECK_THAT(error_for("aero2:\n  libary: x\n"), Catch::Contains("aero2.libary: unknown key"));
}

TEST_CASE("aero2: the shipped bench configuration loads and asks for libhil first", "[aero2][config]") {
  const auto c = config::load_system_config(AERO2_SOURCE_DIR "/configs/aero2.yaml");
  CHECK(c.backend == "aero2");
  CHECK(c.loop.voltage_limit <= 18.0);
  CHECK(c.aero2.usb_check);
  CHECK(c.aero2.pitch_counts_per_rev == 2880);
}

TEST_CASE("aero2: without libhil, configure names libhil and how to install Quanser's SDK", "[aero2][load]") {
  hal::Aero2Params p;
  p.library = "/nonexistent/quanser/libhil.so";
  p.usb_check = true;  // the libhil message must come first, before any USB look-up
  hal::Aero2Backend b(p);
  try {
    b.configure();
    FAIL("configure() succeeded without libhil");
  } catch (const hal::Error& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK_THAT(
        m, Catch::Contains("libhil") && Catch::Contains("quanser-sdk") && Catch::Contains("aero2.library"));
    CHECK_THAT(m, Catch::Contains("/nonexistent/quanser/libhil.so"));
  }
  CHECK(b.state() == hal::Aero2Backend::State::closed);
}

TEST_CASE("aero2: a libhil without a needed function is named", "[aero2][load]") {
  hal::Aero2Params p;
  p.library = aero2::hil_test::incomplete_hil_path().string();
  p.usb_check = false;
  hal::Aero2Backend b(p);
  try {
    b.configure();
    FAIL("configure() succeeded with an incomplete libhil");
  } catch (const hal::Error& e) {
    CHECK_THAT(std::string(e.what()), Catch::Contains("has no function hil_watchdog_reload"));
  }
}

TEST_CASE("aero2: USB presence check says what is wrong and how to find the VID:PID", "[aero2][usb]") {
  TempDir dir("usb");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = true;
  SECTION("the shipped placeholder 0000:0000") {
    hal::Aero2Backend b(p);
    REQUIRE_THROWS_WITH(b.configure(), Catch::Contains("placeholder") && Catch::Contains("lsusb"));
  }
  SECTION("an id that is not on the bus") {
    p.usb = {0xfffe, 0xfffd};
    hal::Aero2Backend b(p);
    try {
      b.configure();
      FAIL("configure() found a USB device fffe:fffd");
    } catch (const hal::Error& e) {
      const std::string m = e.what();
      std::printf("usb presence check here: %s\n", m.c_str());
      // In a container libusb_init itself fails; on a host the bus is listed and the device is absent.
      const bool no_usb = m.find("libusb_init failed") != std::string::npos;
      if (no_usb) {
        CHECK_THAT(m, Catch::Contains("aero2.usb.check: false"));
      } else {
        CHECK_THAT(m, Catch::Contains("no USB device fffe:fffd") && Catch::Contains("lsusb"));
      }
    }
  }
  // The board was never opened: the presence check comes before hil_open.
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  for (const auto& c : calls) CHECK(c.name != "hil_open");
}

TEST_CASE("aero2: configure, activate and deactivate follow the safe sequence", "[aero2][sequence]") {
  TempDir dir("seq");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  hal::Aero2Backend b(p);
  b.configure();
  CHECK(b.state() == hal::Aero2Backend::State::configured);
  CHECK_FALSE(b.amplifiers_enabled());
  b.activate();
  CHECK_FALSE(
      b.amplifiers_enabled());  // enabled by the first tick's write, after its read started the watchdog
  hal::Measurement m;
  for (int k = 0; k < 50; ++k) {
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{2.0}) == hal::IoStatus::ok);
    CHECK(b.amplifiers_enabled());
  }
  b.deactivate();
  b.deactivate();  // idempotent: no second sequence
  CHECK(b.state() == hal::Aero2Backend::State::safe);
  CHECK(b.write(hal::Command{0.0}) == hal::IoStatus::ok);
  CHECK(b.write(hal::Command{1.0}) == hal::IoStatus::fault);
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
  // LED: armed after configure, running after activate, red at the end.
  std::vector<std::string> leds;
  for (const auto& c : calls) {
    if (c.name == "hil_write_other") leds.push_back(c.arg("v"));
  }
  REQUIRE(leds.size() == 3);
  CHECK(leds[0] == "1.000000,0.500000,0.000000");
  CHECK(leds[1] == "0.000000,1.000000,0.000000");
  CHECK(leds[2] == "1.000000,0.000000,0.000000");
  CHECK(index_of_last(calls, "hil_watchdog_stop") - index_of_last(calls, "hil_watchdog_start") > 50);
}

TEST_CASE("aero2: channel map and scaling", "[aero2][scaling]") {
  TempDir dir("scale");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  p.pitch_limit_rad = 80 * kDeg;
  p.current_continuous_a = 1.0;
  SECTION("opposed motors (the paper): u0 = u, u1 = -u; currents u/R; pitch and rate at 2880 counts/rev") {
    hal::Aero2Backend b(p);
    b.configure();
    b.activate();
    hal::Measurement m;
    const double u = 12.0;
    for (int k = 0; k < 500; ++k) {  // 1 s of +12 V: the beam swings up
      REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
      REQUIRE(b.write(hal::Command{u}) == hal::IoStatus::ok);
    }
    REQUIRE(b.read(500 * kPeriod, m) == hal::IoStatus::ok);
    b.cleanup();
    CHECK(m.pitch_counts > 100);  // ≈ ½·0.0682·12·1² rad ≈ 23° of 2880 counts/rev
    CHECK(m.pitch_rad == Approx(2.0 * std::numbers::pi * m.pitch_counts / 2880.0));
    CHECK(std::isfinite(m.pitch_rate_rad_s));
    CHECK(m.pitch_rate_rad_s > 0.1);
    CHECK(m.motor_current_a[0] == Approx(u / 36.0));
    CHECK(m.motor_current_a[1] == Approx(-u / 36.0));
    CHECK(std::isnan(m.truth_pitch_rad));
    const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
    bool saw = false;
    for (const auto& c : calls) {
      if (c.name == "hil_write_analog" && c.arg("v") == "12.000000,-12.000000") saw = c.arg("ch") == "0,1";
    }
    CHECK(saw);
  }
  SECTION("1-DOF mode: motor 1 at 0 V and its amplifier never enabled") {
    p.motor_mode = hal::MotorMode::motor0_only;
    hal::Aero2Backend b(p);
    b.configure();
    b.activate();
    hal::Measurement m;
    for (int k = 0; k < 10; ++k) {
      REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
      REQUIRE(b.write(hal::Command{-6.0}) == hal::IoStatus::ok);
    }
    b.cleanup();
    const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
    for (const auto& c : calls) {
      if (c.name == "hil_write_digital") CHECK(c.arg("v").substr(2) == "0");
      if (c.name == "hil_write_analog") CHECK((c.arg("v") == "-6.000000,0.000000" || all_zero(c.arg("v"))));
    }
  }
}

TEST_CASE("aero2: the reads the backend makes are the documented channels", "[aero2][scaling]") {
  TempDir dir("chan");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  hal::Measurement m;
  REQUIRE(b.read(0.0, m) == hal::IoStatus::ok);
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  // The tick's reads (after the watchdog started); before them, configure's level check reads the
  // accelerometer (other 4000..4002) alone.
  const std::size_t first_tick = index_of_last(calls, "hil_watchdog_start");
  REQUIRE(first_tick < calls.size());
  auto channels_of = [&](const std::string& name) {
    for (std::size_t i = first_tick; i < calls.size(); ++i) {
      if (calls[i].name == name) return calls[i].arg("ch");
    }
    return std::string("none");
  };
  for (std::size_t i = 0; i < calls.size(); ++i) {
    const auto& c = calls[i];
    if (c.name.rfind("hil_read_", 0) != 0) continue;
    if (i < first_tick) {
      CHECK(c.name == "hil_read_other");
      CHECK(c.arg("ch") == "4000,4001,4002");
    } else {
      CHECK(c.arg("via") == "hil_read");  // one transaction
    }
  }
  CHECK(channels_of("hil_read_encoder") == "2");
  CHECK(channels_of("hil_read_analog") == "0,1");
  CHECK(channels_of("hil_read_other") == "14002");
  auto first_channels_of = [&](const std::string& name) {
    for (const auto& c : calls) {
      if (c.name == name) return c.arg("ch");
    }
    return std::string("none");
  };
  CHECK(first_channels_of("hil_write_other") == "11000,11001,11002");
  CHECK(first_channels_of("hil_write_digital") == "0,1");
  CHECK(first_channels_of("hil_set_encoder_counts") == "0,1,2,3");
}

TEST_CASE("aero2: the 80-s protocol and the steps through the emulated libhil match the sim backend",
          "[aero2][protocol]") {
  TempDir dir("proto");
  const auto sim_cfg = load_bench(dir, aero2::hil_test::bench_yaml("sim"));
  const auto emu_path =
      aero2::hil_test::write_file(dir / "emulated.yaml", aero2::hil_test::bench_yaml("aero2"));
  const auto emu_cfg = config::load_system_config(emu_path);
  ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", emu_path.string()},
                 {"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()},
                 {"AERO2_HIL_EMU_LOG_READS", "0"}});

  struct Metrics {
    double profile_mae_deg = 0.0;
    std::vector<eval::StepMetrics> steps;
    std::vector<std::int32_t> profile_counts;
  };
  auto protocol = [](const config::SystemConfig& cfg) {
    Metrics out;
    auto backend = config::make_backend(cfg);
    const auto run = run_on(cfg, *backend, rt::ReferenceProfile::paper_80s());
    REQUIRE_FALSE(run.result.faulted);
    std::vector<double> y, r;
    for (const auto& s : run.result.samples) {
      y.push_back(s.pitch_rad / kDeg);
      r.push_back(s.reference_rad / kDeg);
      out.profile_counts.push_back(
          static_cast<std::int32_t>(std::lround(s.pitch_rad / (2 * std::numbers::pi) * 2880)));
    }
    out.profile_mae_deg = eval::mean_abs_error(y, r);
    for (double target : rt::paper_step_targets_deg()) {
      auto b = config::make_backend(cfg);
      const auto step = run_on(cfg, *b, rt::ReferenceProfile::step(target * kDeg));
      REQUIRE_FALSE(step.result.faulted);
      std::vector<double> t, ys, u;
      for (const auto& s : step.result.samples) {
        t.push_back(s.time_s);
        ys.push_back(s.pitch_rad / kDeg);
        u.push_back(s.voltage);
      }
      out.steps.push_back(eval::step_metrics(t, ys, u, target, 10.0));
    }
    return out;
  };
  const Metrics sim = protocol(sim_cfg);
  const Metrics emu = protocol(emu_cfg);
  std::printf("80-s run mean |e|: sim %.4f deg, emulated libhil %.4f deg\n", sim.profile_mae_deg,
              emu.profile_mae_deg);
  CHECK(std::abs(sim.profile_mae_deg - emu.profile_mae_deg) <= 0.1);
  REQUIRE(sim.steps.size() == emu.steps.size());
  for (std::size_t i = 0; i < sim.steps.size(); ++i) {
    std::printf("step %+5.0f: e_inf sim %+.4f emu %+.4f | Mp sim %.3f emu %.3f | tr sim %.4f emu %.4f\n",
                sim.steps[i].target, sim.steps[i].steady_state_error, emu.steps[i].steady_state_error,
                sim.steps[i].overshoot_pct, emu.steps[i].overshoot_pct, sim.steps[i].rise_time_s,
                emu.steps[i].rise_time_s);
    CHECK(std::abs(sim.steps[i].steady_state_error - emu.steps[i].steady_state_error) <= 0.1);
    CHECK(std::abs(sim.steps[i].rise_time_s - emu.steps[i].rise_time_s) <= kPeriod + 1e-9);
  }
  // The emulator's timing reproduces the sim backend's exactly (same plant, same seed, same quantisation):
  // every measured count is the same, not only the metrics.
  REQUIRE(sim.profile_counts.size() == emu.profile_counts.size());
  std::size_t differing = 0;
  for (std::size_t i = 0; i < sim.profile_counts.size(); ++i)
    differing += sim.profile_counts[i] != emu.profile_counts[i];
  CHECK(differing == 0);
}

TEST_CASE("aero2: an operator stop (the daemon's SIGTERM path) ends in the safe sequence", "[aero2][exit]") {
  const auto r = run_emulated("", {}, rt::ReferenceProfile::paper_80s(), 6000);
  REQUIRE(r.run.result.faulted);
  CHECK(r.run.result.fault.code == hal::FaultCode::requested);
  CHECK(check_safe_start(r.calls) == "");
  CHECK(check_safe_end(r.calls) == "");
  CHECK(safe_stop_delay(r.calls, 6000 * kPeriod) <= kPeriod + 1e-9);
}

TEST_CASE("aero2: each injected fault trips to 0 V and amplifiers off within one base tick",
          "[aero2][trip]") {
  struct Case {
    const char* name;
    std::vector<std::pair<std::string, std::string>> env;
    const char* event;  // the emulator's event marking the fault
    hal::FaultCode code;
    const char* text;
    bool device_gone = false;
  };
  const std::vector<Case> cases = {
      {"read error",
       {{"AERO2_HIL_EMU_READ_ERROR_AFTER", "3000"}},
       "read_errors_start",
       hal::FaultCode::device_error,
       "hil_read failed: emulated libhil: a USB read transfer failed (injected read error) (HIL "
       "error -10002)"},
      {"watchdog expiry",
       {{"AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER", "3000"}},
       "watchdog_expired",
       hal::FaultCode::watchdog_expired,
       "the hardware watchdog had expired (timeout 100 ms)"},
      // The peak limit acts on |i| low-passed over 10 ms (a one-sample spike below 11 A passes; the sustained
      // case and its bound: "current spikes of one sample ..." below): 12 A crosses it in the first tick.
      {"over-current (peak)",
       {{"AERO2_HIL_EMU_OVERCURRENT_AFTER", "3000"}, {"AERO2_HIL_EMU_OVERCURRENT_A", "12"}},
       "overcurrent",
       hal::FaultCode::over_current,
       "beyond the peak limit 2.00 A"},
      {"USB unplug seen by libhil",
       {{"AERO2_HIL_EMU_UNPLUG_AFTER", "3000"}},
       "unplugged",
       hal::FaultCode::device_error,
       "failed: emulated libhil: the device was disconnected (injected unplug)",
       true},
  };
  for (const auto& c : cases) {
    DYNAMIC_SECTION(c.name) {
      const auto r = run_emulated("", c.env, rt::ReferenceProfile::paper_80s());
      REQUIRE(r.run.result.faulted);
      const auto& f = r.run.result.fault;
      INFO(f.message());
      CHECK(f.code == c.code);
      CHECK_THAT(std::string(f.message()), Catch::Contains(c.text));
      const HilCall* ev = find_event(r.calls, c.event);
      REQUIRE(ev != nullptr);
      CHECK(check_safe_start(r.calls) == "");
      CHECK(check_safe_end(r.calls, c.device_gone) == "");
      const double delay = safe_stop_delay(r.calls, ev->t);
      CHECK(delay >= 0.0);
      CHECK(delay <= kPeriod + 1e-9);
      // The loop's last sample is the faulted tick, at most one tick after the fault appeared.
      CHECK(r.run.result.samples.back().time_s - ev->t <= kPeriod + 1e-9);
    }
  }
}

TEST_CASE("aero2: the continuous (RMS) current limit trips after the filter's time", "[aero2][trip]") {
  // 0.8 A on motor 0 from cycle 1000 (2 s) while the beam rests at 0°: with τ = 2 s the filtered i² crosses
  // 0.5² at t = −τ·ln(1 − 0.25/0.64) = 0.991 s later.
  const auto r =
      run_emulated("  current: {continuous_a: 0.5, peak_a: 2.0, time_constant_s: 2.0}\n",
                   {{"AERO2_HIL_EMU_OVERCURRENT_AFTER", "1000"}, {"AERO2_HIL_EMU_OVERCURRENT_A", "0.8"}},
                   rt::ReferenceProfile::constant(0.0, 10.0));
  REQUIRE(r.run.result.faulted);
  CHECK(r.run.result.fault.code == hal::FaultCode::over_current);
  CHECK_THAT(std::string(r.run.result.fault.message()),
             Catch::Contains("RMS current") && Catch::Contains("0.50 A"));
  const HilCall* ev = find_event(r.calls, "overcurrent");
  REQUIRE(ev != nullptr);
  const double expected = -2.0 * std::log(1.0 - 0.25 / 0.64);
  const double delay = r.run.result.samples.back().time_s - ev->t;
  std::printf("continuous-current trip %.3f s after the over-current began (first-order filter: %.3f s)\n",
              delay, expected);
  CHECK(delay == Approx(expected).margin(0.01));
  CHECK(check_safe_end(r.calls) == "");
}

TEST_CASE("aero2: a stuck encoder trips on the rate-channel check once the beam moves", "[aero2][trip]") {
  // Stuck at 10.2 s, while the beam rises to the 5° reference: the rate channel still reports motion.
  const auto r =
      run_emulated("  rate_check: {tolerance_deg: 1.0, time_constant_s: 0.5}\n",
                   {{"AERO2_HIL_EMU_STUCK_ENCODER_AFTER", "5100"}}, rt::ReferenceProfile::paper_80s());
  REQUIRE(r.run.result.faulted);
  CHECK(r.run.result.fault.code == hal::FaultCode::device_error);
  CHECK_THAT(std::string(r.run.result.fault.message()), Catch::Contains("stuck or slipping encoder"));
  const HilCall* ev = find_event(r.calls, "stuck_encoder");
  REQUIRE(ev != nullptr);
  const double detect = r.run.result.samples.back().time_s - ev->t;
  std::printf("stuck encoder detected %.3f s after it stuck\n", detect);
  CHECK(detect > 0.0);
  CHECK(detect < 0.5);
  CHECK(check_safe_end(r.calls) == "");
  // and the safe stop happened in the tick that detected it
  const double delay = safe_stop_delay(r.calls, r.run.result.samples.back().time_s);
  CHECK(delay == Approx(0.0).margin(1e-9));
}

TEST_CASE("aero2: the rate check stays quiet through the whole protocol without faults", "[aero2][trip]") {
  const auto r = run_emulated("  rate_check: {tolerance_deg: 0.5, time_constant_s: 0.5}\n", {},
                              rt::ReferenceProfile::paper_80s());
  CHECK_FALSE(r.run.result.faulted);
  INFO(r.run.result.fault.message());
}

TEST_CASE("aero2: the backend's pitch limit trips before the loop's soft limit", "[aero2][trip]") {
  const auto r =
      // The backend's trip itself: the safety filter, which would hold the beam inside 28°, is off.
      run_emulated("  pitch_limit_deg: 30\nsafety: {enabled: false}\n", {},
                   rt::ReferenceProfile::step(35 * kDeg, 1.0, 10.0));
  REQUIRE(r.run.result.faulted);
  CHECK(r.run.result.fault.code == hal::FaultCode::pitch_limit);
  CHECK_THAT(std::string(r.run.result.fault.message()),
             Catch::Contains("beyond aero2.pitch_limit_deg 30.0 deg"));
  CHECK(std::abs(r.run.result.samples.back().pitch_rad) / kDeg == Approx(30.0).margin(0.2));
  CHECK(check_safe_end(r.calls) == "");
}

TEST_CASE("aero2: a hot-unplug notification trips at the next tick", "[aero2][trip][usb]") {
  TempDir dir("unplug");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_LOG_READS", "0"}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  p.usb = {0x1234, 0xabcd};
  hal::Aero2Backend b(p);
  b.configure();
  b.activate();
  hal::Measurement m;
  for (int k = 0; k < 100; ++k) {
    REQUIRE(b.read(k * kPeriod, m) == hal::IoStatus::ok);
    REQUIRE(b.write(hal::Command{3.0}) == hal::IoStatus::ok);
  }
  // The USB monitor's event thread does exactly this on LIBUSB_HOTPLUG_EVENT_DEVICE_LEFT.
  std::thread([&] { b.notify_device_lost(); }).join();
  CHECK(b.read(100 * kPeriod, m) == hal::IoStatus::fault);
  CHECK(b.fault().code == hal::FaultCode::device_lost);
  CHECK_THAT(std::string(b.fault().message()), Catch::Contains("1234:abcd") && Catch::Contains("unplugged"));
  CHECK_FALSE(b.amplifiers_enabled());
  b.cleanup();
  CHECK(check_safe_end(aero2::hil_test::read_call_log(dir / "calls.log")) == "");
}

TEST_CASE("aero2: an open failure is reported with Quanser's text and the call", "[aero2][trip]") {
  TempDir dir("open");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_FAIL_OPEN", "1"}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  hal::Aero2Backend b(p);
  REQUIRE_THROWS_WITH(b.configure(),
                      Catch::Contains("hil_open(\"quanser_aero2_usb\", \"0\") failed: emulated libhil: "
                                      "the board could not be opened (injected open failure) "
                                      "(HIL error -10001)"));
  CHECK(b.state() == hal::Aero2Backend::State::closed);
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  for (const auto& c : calls) CHECK((c.name == "hil_open"));
}

TEST_CASE("aero2: the watchdog does not run before the loop's first tick", "[aero2][watchdog]") {
  // It used to start at configure(): 200 ms of set-up tripped a 20-ms watchdog before the first tick. Now
  // configure() and activate() leave it stopped and the first read() starts it.
  TempDir dir("wdwall");
  ScopedEnv env(
      {{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_WATCHDOG_CLOCK", "wall"}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  p.watchdog_timeout_s = 0.02;
  hal::Aero2Backend b(p);
  b.configure();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // ten timeouts, even on a loaded machine
  b.activate();
  CHECK_FALSE(b.watchdog_running());
  hal::Measurement m;
  REQUIRE(b.read(0.0, m) == hal::IoStatus::ok);
  CHECK(b.watchdog_running());
  REQUIRE(b.write(hal::Command{0.0}) == hal::IoStatus::ok);
  b.cleanup();
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(find_event(calls, "watchdog_expired") == nullptr);
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
}

TEST_CASE("aero2: an exception unwinding past the backend still ends in the safe sequence", "[aero2][exit]") {
  TempDir dir("exc");
  ScopedEnv env({{"AERO2_HIL_EMU_LOG", (dir / "calls.log").string()}, {"AERO2_HIL_EMU_LOG_READS", "0"}});
  hal::Aero2Params p;
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  try {
    hal::Aero2Backend b(p);
    b.configure();
    b.activate();
    hal::Measurement m;
    for (int k = 0; k < 20; ++k) {
      (void)b.read(k * kPeriod, m);
      (void)b.write(hal::Command{5.0});
    }
    throw std::runtime_error("something above the backend failed");
  } catch (const std::runtime_error&) {
  }
  CHECK(check_safe_end(aero2::hil_test::read_call_log(dir / "calls.log")) == "");
}

namespace {

// Runs `body` in a child process with an active backend at 5 V, returns the child's wait status.
template <typename Body>
int in_child(const std::filesystem::path& log, Body body) {
  std::fflush(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    setenv("AERO2_HIL_EMU_LOG", log.c_str(), 1);
    setenv("AERO2_HIL_EMU_LOG_READS", "0", 1);
    hal::Aero2Params p;
    p.library = aero2::hil_test::emulated_hil_path().string();
    p.usb_check = false;
    auto* b = new hal::Aero2Backend(p);  // never deleted: only the process-wide safety net can stop it
    b->configure();
    b->activate();
    hal::Measurement m;
    for (int k = 0; k < 20; ++k) {
      (void)b->read(k * kPeriod, m);
      (void)b->write(hal::Command{5.0});
    }
    body();
    _exit(99);  // not reached
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return status;
}

}  // namespace

TEST_CASE("aero2: exit() and std::terminate with an active board still end in the safe sequence",
          "[aero2][exit]") {
  TempDir dir("exit");
  SECTION("exit(3)") {
    const int status = in_child(dir / "calls.log", [] { std::exit(3); });
    REQUIRE(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 3);
  }
  SECTION("std::terminate") {
    const int status = in_child(dir / "calls.log", [] {
      std::signal(SIGABRT,
                  SIG_DFL);  // Catch2's fatal-signal handler would report the child's abort as a failure
      std::terminate();
    });
    REQUIRE(WIFSIGNALED(status));
    CHECK(WTERMSIG(status) == SIGABRT);
  }
  const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
  CHECK(check_safe_start(calls) == "");
  CHECK(check_safe_end(calls) == "");
}

// ---- The bench's first hour (issue 28): level zero, refusals, spikes, lag -----------------------------

namespace {

// configure() on the emulated board with `env`; the message of what it threw ("" when it did not).
std::string configure_error(hal::Aero2Params p, std::vector<std::pair<std::string, std::string>> env,
                            const TempDir& dir, double* level_deg = nullptr, std::string* warning = nullptr) {
  env.emplace_back("AERO2_HIL_EMU_LOG", (dir / "calls.log").string());
  ScopedEnv scoped(env);
  p.library = aero2::hil_test::emulated_hil_path().string();
  p.usb_check = false;
  hal::Aero2Backend b(p);
  std::string error;
  try {
    b.configure();
    if (level_deg != nullptr) *level_deg = b.level_rad() / kDeg;
    if (warning != nullptr) *warning = b.setup_warning();
  } catch (const std::exception& e) {
    error = e.what();
  }
  b.cleanup();
  return error;
}

bool zeroed(const std::vector<HilCall>& calls) {
  return std::any_of(calls.begin(), calls.end(),
                     [](const HilCall& c) { return c.name == "hil_set_encoder_counts" && c.ok(); });
}

// The backend alone at 0 V for `ticks` base periods (configure, activate, read/write): the first fault.
hal::Fault drive_at_rest(const config::SystemConfig& cfg, int ticks, int* fault_tick = nullptr) {
  hal::Aero2Backend b(cfg.aero2);
  b.configure();
  b.activate();
  hal::Fault f;
  hal::Measurement m;
  for (int k = 0; k < ticks; ++k) {
    if (b.read(k * kPeriod, m) != hal::IoStatus::ok || b.write(hal::Command{0.0}) != hal::IoStatus::ok) {
      f = b.fault();
      if (fault_tick != nullptr) *fault_tick = k;
      break;
    }
  }
  b.cleanup();
  return f;
}

}  // namespace

TEST_CASE("aero2: a beam resting off level is refused at configure with the angle measured",
          "[aero2][level]") {
  TempDir dir("level");
  hal::Aero2Params p;  // level.max_deg 3 (default)
  SECTION("8 deg off level: refused, the encoder not zeroed, the board closed") {
    // Before the level check, configure zeroed here and every limit moved by 8°.
    const std::string e = configure_error(p, {{"AERO2_HIL_EMU_REST_TILT_DEG", "8"}}, dir);
    INFO(e);
    CHECK_THAT(e, Catch::Contains("the beam rests +8.0 deg off level") &&
                      Catch::Contains("aero2.level.max_deg 3.0") && Catch::Contains("not zeroed"));
    const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
    CHECK_FALSE(zeroed(calls));
    CHECK(index_of_last(calls, "hil_close") < calls.size());
  }
  SECTION("the other way, -5 deg") {
    CHECK_THAT(configure_error(p, {{"AERO2_HIL_EMU_REST_TILT_DEG", "-5"}}, dir),
               Catch::Contains("rests -5.0 deg off level"));
  }
  SECTION("2 deg off level: within the 3 deg, zeroed, and the angle measured to 0.01 deg") {
    double level = 0.0;
    CHECK(configure_error(p, {{"AERO2_HIL_EMU_REST_TILT_DEG", "2"}}, dir, &level).empty());
    CHECK(level == Approx(2.0).margin(0.01));
    CHECK(zeroed(aero2::hil_test::read_call_log(dir / "calls.log")));
  }
  SECTION("level.max_deg: 0 skips the check (and the accelerometer)") {
    p.level_max_rad = 0.0;
    CHECK(configure_error(p, {{"AERO2_HIL_EMU_REST_TILT_DEG", "8"}, {"AERO2_HIL_EMU_NO_ACCEL", "1"}}, dir)
              .empty());
  }
  SECTION("no accelerometer: refused, naming it and the key that skips the check") {
    CHECK_THAT(configure_error(p, {{"AERO2_HIL_EMU_NO_ACCEL", "1"}}, dir),
               Catch::Contains("accelerometer") && Catch::Contains("aero2.level.max_deg: 0"));
  }
  SECTION("the axes and their signs come from aero2.level") {
    p.level_along = {0, -1};  // -x: the accelerometer mounted the other way round
    CHECK_THAT(configure_error(p, {{"AERO2_HIL_EMU_REST_TILT_DEG", "8"}}, dir),
               Catch::Contains("rests -8.0 deg off level") && Catch::Contains("-x"));
  }
}

TEST_CASE("aero2: the level section parses strictly", "[aero2][level][config]") {
  TempDir dir("levelcfg");
  const auto c = load_bench(
      dir, aero2::hil_test::bench_yaml("aero2", "  level: {max_deg: 5, along: \"-y\", vertical: \"+z\"}\n"));
  CHECK(c.aero2.level_max_rad == Approx(5.0 * kDeg));
  CHECK(c.aero2.level_along.index == 1);
  CHECK(c.aero2.level_along.sign == -1);
  CHECK_THROWS_WITH(load_bench(dir, aero2::hil_test::bench_yaml("aero2", "  level: {along: \"+z\"}\n")),
                    Catch::Contains("bench.yaml") && Catch::Contains("vertical"));
  CHECK_THROWS_WITH(load_bench(dir, aero2::hil_test::bench_yaml("aero2", "  level: {along: up}\n")),
                    Catch::Contains("bench.yaml") && Catch::Contains("along"));
}

TEST_CASE("aero2: refusals a real board may give", "[aero2][refusal]") {
  TempDir dir("refuse");
  hal::Aero2Params p;
  SECTION("the LED's watchdog expiration state refused: a warning, and the start goes on") {
    // Before: configure aborted (hil.h: most cards support no expiration states for other outputs).
    std::string warning;
    CHECK(configure_error(p, {{"AERO2_HIL_EMU_NO_OTHER_EXPIRATION", "1"}}, dir, nullptr, &warning).empty());
    CHECK_THAT(warning, Catch::Contains("LED") && Catch::Contains("still drops the motors to 0 V"));
    const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
    CHECK(zeroed(calls));
    // The motor and amplifier expiration states are still set (and stay fatal when refused).
    CHECK(index_of_last(calls, "hil_watchdog_set_analog_expiration_state") < calls.size());
    CHECK(index_of_last(calls, "hil_watchdog_set_digital_expiration_state") < calls.size());
  }
  SECTION("... and the loop runs on it: 400 ticks with the amplifiers on, no fault") {
    const auto cfg = load_bench(dir, aero2::hil_test::bench_yaml("aero2"));
    ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string()},
                   {"AERO2_HIL_EMU_NO_OTHER_EXPIRATION", "1"}});
    const hal::Fault f = drive_at_rest(cfg, 400);
    INFO(f.message());
    CHECK_FALSE(f.active());
  }
  SECTION("hil_watchdog_clear: only \"nothing to clear\" is ignored") {
    // A fresh board answers "nothing to clear" (QERR_HIL_WATCHDOG_CLEAR, -599): configure goes on.
    CHECK(configure_error(p, {}, dir).empty());
    const auto calls = aero2::hil_test::read_call_log(dir / "calls.log");
    const auto clear = std::find_if(calls.begin(), calls.end(),
                                    [](const HilCall& c) { return c.name == "hil_watchdog_clear"; });
    REQUIRE(clear != calls.end());
    CHECK(clear->rc == -599);
    // Any other error leaves the outputs protected: configure stops and says so (before: ignored).
    CHECK_THAT(configure_error(p, {{"AERO2_HIL_EMU_CLEAR_FAILS", "1"}}, dir),
               Catch::Contains("hil_watchdog_clear failed") && Catch::Contains("could not be cleared"));
  }
}

TEST_CASE("aero2: where hil_write is refused the backend falls back to separate writes", "[aero2][refusal]") {
  // Before: the first tick's hil_write failed and tripped (device_error).
  const auto r = run_emulated("", {{"AERO2_HIL_EMU_NO_HIL_WRITE", "1"}},
                              rt::ReferenceProfile::constant(5.0 * kDeg, 4.0));
  INFO(r.run.result.fault.message());
  CHECK_FALSE(r.run.result.faulted);
  CHECK(check_safe_start(r.calls) == "");
  CHECK(check_safe_end(r.calls) == "");
  // The beam still follows the step: the writes reached the motors.
  const double last_deg = r.run.result.samples.back().pitch_rad / kDeg;
  std::printf("separate writes (no hil_write): pitch %.2f deg at 4 s of a 5-deg step\n", last_deg);
  CHECK(last_deg == Approx(5.0).margin(1.0));
}

TEST_CASE("aero2: after a watchdog expiry a refused read counts as the expiry", "[aero2][watchdog]") {
  // Both behaviours of a board after an expiry: writes refused (the emulator's default) and reads refused
  // too (AERO2_HIL_EMU_EXPIRY_REFUSES_READS; before: "hil_read failed", a device error).
  for (const bool refuses_reads : {false, true}) {
    DYNAMIC_SECTION("reads refused after expiry: " << refuses_reads) {
      std::vector<std::pair<std::string, std::string>> env = {
          {"AERO2_HIL_EMU_WATCHDOG_EXPIRE_AFTER", "3000"}};
      if (refuses_reads) env.emplace_back("AERO2_HIL_EMU_EXPIRY_REFUSES_READS", "1");
      const auto r = run_emulated("", env, rt::ReferenceProfile::paper_80s());
      REQUIRE(r.run.result.faulted);
      INFO(r.run.result.fault.message());
      CHECK(r.run.result.fault.code == hal::FaultCode::watchdog_expired);
      CHECK_THAT(std::string(r.run.result.fault.message()),
                 Catch::Contains("the hardware watchdog had expired"));
      const HilCall* ev = find_event(r.calls, "watchdog_expired");
      REQUIRE(ev != nullptr);
      CHECK(r.run.result.samples.back().time_s - ev->t <= kPeriod + 1e-9);
      CHECK(check_safe_end(r.calls) == "");
    }
  }
}

TEST_CASE("aero2: current spikes of one sample do not trip, a sustained over-current does within the bound",
          "[aero2][trip][current]") {
  TempDir dir("spike");
  const auto cfg = load_bench(dir, aero2::hil_test::bench_yaml("aero2"));
  const double tau = cfg.aero2.current_peak_time_constant_s;  // 10 ms
  REQUIRE(tau == Approx(0.01));
  SECTION("one sample of +8 A (a reading of 8 A at rest) does not trip") {
    // Before: any sample above 2 A tripped. A one-sample spike S moves the 10-ms filter by S·(1 − e^(−2/10))
    // = 0.18·S: 1.45 A for 8 A, below the 2-A peak limit (spikes up to 11 A pass).
    ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string()},
                   {"AERO2_HIL_EMU_CURRENT_SPIKE_AT", "200"},
                   {"AERO2_HIL_EMU_OVERCURRENT_A", "8"}});
    const hal::Fault f = drive_at_rest(cfg, 400);
    INFO(f.message());
    CHECK_FALSE(f.active());
  }
  SECTION("the same spike with peak_time_constant_ms: 0 (the old instantaneous trip) trips: the defect") {
    const auto instant =
        load_bench(dir, aero2::hil_test::bench_yaml("aero2", "  current: {peak_time_constant_ms: 0}\n"));
    ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string()},
                   {"AERO2_HIL_EMU_CURRENT_SPIKE_AT", "200"},
                   {"AERO2_HIL_EMU_OVERCURRENT_A", "8"}});
    int tick = -1;
    const hal::Fault f = drive_at_rest(instant, 400, &tick);
    CHECK(f.code == hal::FaultCode::over_current);
    CHECK(tick == 200);
  }
  SECTION("a sustained 3 A trips within tau*ln(I/(I-2)) + one tick") {
    ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string()},
                   {"AERO2_HIL_EMU_OVERCURRENT_AFTER", "200"},
                   {"AERO2_HIL_EMU_OVERCURRENT_A", "3"}});
    int tick = -1;
    const hal::Fault f = drive_at_rest(cfg, 400, &tick);
    REQUIRE(f.active());
    CHECK(f.code == hal::FaultCode::over_current);
    CHECK_THAT(std::string(f.message()), Catch::Contains("beyond the peak limit 2.00 A"));
    // Tick k reads the emulator's cycle k: the over-current began after tick 199's reading, so it has lasted
    // at most (tick − 199) periods when tick `tick` trips.
    const double after_s = (tick - 199) * kPeriod;
    const double bound_s = tau * std::log(3.0 / (3.0 - 2.0)) + kPeriod;
    std::printf("sustained 3 A: peak trip %.1f ms after it began (bound %.1f ms)\n", after_s * 1e3,
                bound_s * 1e3);
    CHECK(after_s >= 0.0);
    CHECK(after_s <= bound_s + 1e-9);
  }
}

TEST_CASE("aero2: the rate check compensates the rate channel's lag", "[aero2][trip][rate]") {
  // A fast hand lift (30° over 0.25 s: up to 377 deg/s) with the rate channel 20 ms behind the encoder: the
  // lag alone makes the sum reach L·ω = 7.5°, beyond the 3° tolerance (+ dt·|ω| = 0.75° of widening).
  TempDir dir("lag");
  const auto lift = aero2::hil_test::write_file(dir / "lift", "");
  auto run = [&](const std::string& rate_check) {
    const auto cfg = load_bench(dir, aero2::hil_test::bench_yaml("aero2", rate_check));
    ScopedEnv env({{"AERO2_HIL_EMU_CONFIG", (dir / "bench.yaml").string()},
                   {"AERO2_HIL_EMU_RATE_LAG_MS", "20"},
                   {"AERO2_HIL_EMU_HAND_LIFT_FILE", lift.string()},
                   {"AERO2_HIL_EMU_HAND_LIFT_DEG", "30"},
                   {"AERO2_HIL_EMU_HAND_LIFT_S", "0.25"}});
    return drive_at_rest(cfg, 500);
  };
  SECTION("without the lag configured the fast lift is a nuisance trip (the defect reproduced)") {
    const hal::Fault f = run("  rate_check: {tolerance_deg: 3, lag_ms: 0}\n");
    CHECK(f.active());
    CHECK_THAT(std::string(f.message()), Catch::Contains("disagree"));
  }
  SECTION("with rate_check.lag_ms: 20 it stays quiet") {
    const hal::Fault f = run("  rate_check: {tolerance_deg: 3, lag_ms: 20}\n");
    INFO(f.message());
    CHECK_FALSE(f.active());
  }
}
