// The braking-envelope safety filter (rt/src/safety_filter.cpp, docs/safety.md): hostile controllers in
// process and through the external-controller socket are held inside the envelope on the nominal plant and on
// a heavier beam with a weaker amplifier the filter is not told of; the integral PPO's fault at imbalance
// −0.2 (issue 23) no longer happens; the nominal protocol is untouched; config errors name file:line:key.
#include <unistd.h>

#include <algorithm>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "aero2/controllers/controller.hpp"
#include "aero2/controllers/lqi_controller.hpp"
#include "aero2/eval/evaluation.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/rt/safety_filter.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/sim/plant_config.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// configs/sim.yaml's loop and plant; `extra`: more top-level sections, `controllers`: more controllers.
config::SystemConfig sim_config(const std::string& extra = "", const std::string& controllers = "") {
  return config::load_system_config_string(
      "backend: sim\nloop: {voltage_limit: 24, pitch_limit_deg: 60}\n"
      "controllers:\n  ppo: {policy: " AERO2_SOURCE_DIR "/policies/ppo_paper.safetensors}\n" +
          controllers + extra,
      "/tmp/safety-test.yaml");
}

// The acceptance's mismatched bench: J_p 25 % above the model, the motors get 85 % of the voltage.
config::SystemConfig heavy_weak(config::SystemConfig c) {
  c.sim.plant.model = sim::scale_inertia(c.sim.plant.model, 1.25);
  c.sim.plant.delivered_voltage_scale = 0.85;
  return c;
}

enum class Hostility { plus, minus, bang, reverse, random };
constexpr const char* kHostilityNames[] = {"plus", "minus", "bang", "reverse", "random"};

// A controller that tries to put the beam into a stop, every base tick.
class HostileController final : public ctl::Controller {
 public:
  HostileController(Hostility h, double limit, double edge_rad, std::uint64_t seed)
      : h_(h), limit_(limit), edge_(edge_rad), rng_(seed) {}
  std::string_view name() const noexcept override { return "hostile"; }
  double period_s() const noexcept override { return 0.002; }
  void reset(const ctl::ControlInput&) noexcept override {}
  ctl::ControlOutput update(const ctl::ControlInput& in) noexcept override {
    double u = 0.0;
    switch (h_) {
      case Hostility::plus:
        u = limit_;
        break;
      case Hostility::minus:
        u = -limit_;
        break;
      case Hostility::bang:
        u = in.pitch_rad >= 0.0 ? limit_ : -limit_;
        break;
      case Hostility::reverse:
        // Full voltage towards one edge, reversed only 3° before it: the latest a controller could brake.
        if (in.pitch_rad > edge_ - 3.0 * kDeg) direction_ = -1.0;
        if (in.pitch_rad < -edge_ + 3.0 * kDeg) direction_ = 1.0;
        u = direction_ * limit_;
        break;
      case Hostility::random:
        u = std::uniform_real_distribution<double>(-limit_, limit_)(rng_);
        break;
    }
    return {u, ctl::UpdateStatus::ok};
  }

 private:
  Hostility h_;
  double limit_;
  double edge_;
  double direction_ = 1.0;
  std::mt19937_64 rng_;
};

struct HostileRun {
  bool faulted = false;
  double max_abs_pitch_deg = 0.0;
  std::uint64_t interventions = 0;
};

HostileRun run_hostile(const config::SystemConfig& config, ctl::Controller& controller, double seconds) {
  auto backend = config::make_sim_backend(config);
  backend->configure();
  backend->activate();
  ctl::Controller* slots[] = {&controller};
  rt::ControlLoop loop(config.loop, *backend, slots, 0);
  loop.request_arm(true);
  HostileRun r;
  const auto ticks = static_cast<std::uint64_t>(std::llround(seconds / config.loop.base_period_s));
  for (std::uint64_t k = 0; k < ticks; ++k) {
    if (loop.tick(k, 0.0) == rt::LoopState::faulted) {
      r.faulted = true;
      break;
    }
    r.max_abs_pitch_deg = std::max(r.max_abs_pitch_deg, std::abs(loop.last().truth_pitch_rad) / kDeg);
  }
  r.interventions = loop.last().safety_interventions;
  backend->deactivate();
  return r;
}

double envelope_deg(const config::SystemConfig& c) {
  return std::max(c.loop.safety.envelope_max_rad, -c.loop.safety.envelope_min_rad) / kDeg;
}

}  // namespace

TEST_CASE("safety filter: hostile controllers stay inside the envelope", "[safety]") {
  const auto nominal = sim_config();
  const auto mismatched = heavy_weak(nominal);
  const double env = envelope_deg(nominal);
  CHECK(env == Approx(58.0));  // the default: 2° inside loop.pitch_limit_deg
  for (const auto* plant : {&nominal, &mismatched}) {
    for (const Hostility h :
         {Hostility::plus, Hostility::minus, Hostility::bang, Hostility::reverse, Hostility::random}) {
      for (std::uint64_t seed = 1; seed <= (h == Hostility::random ? 3U : 1U); ++seed) {
        HostileController c(h, plant->loop.voltage_limit, env * kDeg, seed);
        const HostileRun r = run_hostile(*plant, c, 30.0);
        // Printed: docs/safety.md's table.
        WARN("in process, " << (plant == &nominal ? "nominal" : "J+25%, V-15%") << ", "
                            << kHostilityNames[static_cast<int>(h)] << ", seed " << seed << ": max |pitch| "
                            << r.max_abs_pitch_deg << " deg, " << r.interventions << " interventions"
                            << (r.faulted ? ", FAULT" : ""));
        CHECK_FALSE(r.faulted);
        CHECK(r.max_abs_pitch_deg <= env + 1.0);
        // The driven cases reach the envelope's neighbourhood only because the filter acts.
        if (h != Hostility::random) {
          CHECK(r.interventions > 0);
          CHECK(r.max_abs_pitch_deg > env - 5.0);
        }
      }
    }
  }
}

TEST_CASE("safety filter: the three model errors at once", "[safety]") {
  // Last session's filter covered J_p +25 % with 85 % voltage, or an imbalance of 0.5 rad/s², but not both:
  // constant +24 V reached the stop (62 deg). The structured margins cover them together.
  auto c = heavy_weak(sim_config());
  c.sim.plant.imbalance = 0.5;
  HostileController push(Hostility::plus, 24.0, 0.0, 1);
  const HostileRun r = run_hostile(c, push, 20.0);
  WARN("J+25%, V-15%, imbalance +0.5, constant +24 V: max |pitch| " << r.max_abs_pitch_deg << " deg, "
                                                                    << r.interventions << " interventions");
  CHECK_FALSE(r.faulted);
  CHECK(r.max_abs_pitch_deg <= envelope_deg(c) + 1.0);
  CHECK(r.max_abs_pitch_deg > envelope_deg(c) - 8.0);
}

TEST_CASE("safety filter: the PPO policies on the heavier, unbalanced beam (grid regression)", "[safety]") {
  // Last session's grid: both PPO policies tripped at 60 deg on J_p × 1.25 with imbalance ±0.5 (80-s
  // profile).
  for (const char* policy : {"ppo_paper", "ppo_integral"}) {
    for (const double imbalance : {-0.5, 0.5}) {
      auto c = config::load_system_config_string(
          std::string("backend: sim\nloop: {voltage_limit: 24, pitch_limit_deg: 60}\n"
                      "plant: {inertia_scale: 1.25, imbalance: ") +
              std::to_string(imbalance) + "}\ncontrollers:\n  ppo: {policy: " AERO2_SOURCE_DIR "/policies/" +
              policy + ".safetensors}\n",
          "/tmp/safety-grid.yaml");
      const auto r = eval::run_protocol_segment(c, "ppo", rt::ReferenceProfile::paper_80s());
      double worst = 0.0;
      for (const auto& s : r.samples) worst = std::max(worst, std::abs(s.truth_pitch_rad) / kDeg);
      WARN(policy << ", J+25%, imbalance " << imbalance << ": max |pitch| " << worst << " deg"
                  << (r.faulted ? ", FAULT" : ""));
      CHECK_FALSE(r.faulted);
      CHECK(worst <= envelope_deg(c) + 1.0);
    }
  }
}

TEST_CASE("safety filter: hostile controllers through the external-controller socket", "[safety][external]") {
  // examples/external/hostile.py in lockstep (virtual clock), every 10 ms, on both plants.
  char tmpl[] = "/tmp/aero2-safety-ext-XXXXXX";
  const char* dir = ::mkdtemp(tmpl);
  REQUIRE(dir != nullptr);
  for (const bool mismatch : {false, true}) {
    for (const std::string mode : {"plus", "minus", "bang", "reverse", "random"}) {
      const auto base =
          sim_config("", std::string("  external:\n    socket: ") + dir +
                             "/ext.sock\n    period_ms: 10\n    command: [python3, " AERO2_SOURCE_DIR
                             "/examples/external/hostile.py, --mode, " +
                             mode + "]\n");
      const auto c = mismatch ? heavy_weak(base) : base;
      auto ext = config::make_controller(c, "external");
      ext->prepare(ctl::ExecutionMode::virtual_clock);
      const HostileRun r = run_hostile(c, *ext, 20.0);
      WARN("external, " << (mismatch ? "J+25%, V-15%" : "nominal") << ", " << mode << ": max |pitch| "
                        << r.max_abs_pitch_deg << " deg, " << r.interventions << " interventions"
                        << (r.faulted ? ", FAULT" : ""));
      CHECK_FALSE(r.faulted);
      CHECK(r.max_abs_pitch_deg <= envelope_deg(c) + 1.0);
      if (mode != "random") CHECK(r.interventions > 0);
    }
  }
  std::filesystem::remove_all(dir);
}

namespace {

// The applied voltage while a constant +24 V controller is held at the edge: the last `measure` seconds of a
// `seconds`-long run (the beam reaches the edge in about 2 s and settles).
struct EdgeVoltage {
  double mean = 0.0, rms = 0.0, peak_to_peak = 0.0, max_abs_pitch_deg = 0.0;
  bool faulted = false;
};

EdgeVoltage edge_voltage(const config::SystemConfig& config, double seconds, double measure) {
  auto backend = config::make_sim_backend(config);
  backend->configure();
  backend->activate();
  HostileController c(Hostility::plus, config.loop.voltage_limit, 0.0, 1);
  ctl::Controller* slots[] = {&c};
  rt::ControlLoop loop(config.loop, *backend, slots, 0);
  loop.request_arm(true);
  EdgeVoltage r;
  const auto ticks = static_cast<std::uint64_t>(std::llround(seconds / config.loop.base_period_s));
  const auto from = static_cast<std::uint64_t>(std::llround((seconds - measure) / config.loop.base_period_s));
  double sum = 0.0, sum2 = 0.0, lo = 1e9, hi = -1e9;
  std::uint64_t n = 0;
  for (std::uint64_t k = 0; k < ticks; ++k) {
    if (loop.tick(k, 0.0) == rt::LoopState::faulted) {
      r.faulted = true;
      break;
    }
    r.max_abs_pitch_deg = std::max(r.max_abs_pitch_deg, std::abs(loop.last().truth_pitch_rad) / kDeg);
    if (k < from) continue;
    const double v = loop.last().voltage;
    sum += v;
    sum2 += v * v;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
    ++n;
  }
  backend->deactivate();
  if (n > 0) {
    r.mean = sum / static_cast<double>(n);
    r.rms = std::sqrt(sum2 / static_cast<double>(n));
    r.peak_to_peak = hi - lo;
  }
  return r;
}

}  // namespace

TEST_CASE("safety filter: a controller pushing into the edge gets a smooth voltage", "[safety][chatter]") {
  // Issue 23's chattering: against constant +24 V the filter alternated between the voltage limits at the
  // edge (RMS 23 V of 24 V, peak-to-peak 48 V), which on the bench exceeds the Aero 2's 0.5 A continuous
  // rating (18 V across the 36-ohm motor model). Held at the edge the beam needs only the voltage that
  // balances gravity there (about 10 V at 57 deg nominal, 12 V on the heavier beam with 85 % voltage). The
  // continuous rating is a limit on the RMS: it must stay below 18 V and within 15 % of the mean (the ripple
  // small against the hold; measured 11.3 V against 10.0 V), and the voltage must never swing across half the
  // range (peak-to-peak below 24 V; measured 20 V: the limit cycle of one encoder count at the edge, about
  // 4 V per count and the rate estimate's answer to it, docs/safety.md).
  const auto nominal = sim_config();
  const auto mismatched = heavy_weak(nominal);
  for (const auto* plant : {&nominal, &mismatched}) {
    const EdgeVoltage r = edge_voltage(*plant, 20.0, 10.0);
    WARN("constant +24 V at the edge, "
         << (plant == &nominal ? "nominal" : "J+25%, V-15%") << ": mean " << r.mean << " V, RMS " << r.rms
         << " V, peak-to-peak " << r.peak_to_peak << " V, max |pitch| " << r.max_abs_pitch_deg << " deg");
    CHECK_FALSE(r.faulted);
    CHECK(r.max_abs_pitch_deg <= envelope_deg(*plant) + 1.0);
    CHECK(r.max_abs_pitch_deg > envelope_deg(*plant) - 8.0);  // held near the edge, not somewhere inside
    CHECK(r.rms <= 1.15 * std::abs(r.mean));
    CHECK(r.rms < 18.0);
    CHECK(r.peak_to_peak < 24.0);
  }
}

TEST_CASE("safety filter: disabled, the same hostile controller trips the soft limit", "[safety]") {
  // The test above cannot pass by accident: without the filter the constant +24 V ends in the trip.
  const auto off = sim_config("safety: {enabled: false}\n");
  HostileController c(Hostility::plus, 24.0, 58.0 * kDeg, 1);
  const HostileRun r = run_hostile(off, c, 30.0);
  CHECK(r.faulted);
  CHECK(r.interventions == 0);
}

TEST_CASE("safety filter: long random run (AERO2_SAFETY_SEEDS seeds)", "[safety][long]") {
  // The acceptance's 10,000 seeds: AERO2_SAFETY_SEEDS=10000 build/bin/aero2_tests "[safety][long]"
  const char* env_seeds = std::getenv("AERO2_SAFETY_SEEDS");
  const int seeds = env_seeds ? std::atoi(env_seeds) : 3;
  const auto nominal = sim_config();
  const auto mismatched = heavy_weak(nominal);
  const double env = envelope_deg(nominal);
  for (const auto* plant : {&nominal, &mismatched}) {
    double worst = 0.0;
    int faults = 0;
    std::uint64_t interventions = 0;
    for (int seed = 1; seed <= seeds; ++seed) {
      HostileController c(Hostility::random, 24.0, env * kDeg, static_cast<std::uint64_t>(seed));
      const HostileRun r = run_hostile(*plant, c, 20.0);
      worst = std::max(worst, r.max_abs_pitch_deg);
      faults += r.faulted ? 1 : 0;
      interventions += r.interventions;
    }
    WARN((plant == &nominal ? "nominal" : "J+25%, V-15%")
         << ": " << seeds << " seeds x 20 s, faults " << faults << ", max |pitch| " << worst << " deg, "
         << interventions << " interventions");
    CHECK(faults == 0);
    CHECK(worst <= env + 1.0);
  }
}

TEST_CASE("safety filter: the integral PPO at imbalance -0.2 no longer faults (issue 23)", "[safety]") {
  const std::string ppo =
      "controllers:\n  ppo: {policy: " AERO2_SOURCE_DIR "/policies/ppo_integral.safetensors}\n";
  const auto base = config::load_system_config_string(
      "backend: sim\nloop: {voltage_limit: 24, pitch_limit_deg: 60}\nplant: {imbalance: -0.2}\n" + ppo,
      "/tmp/safety-ppo.yaml");
  SECTION("reproduced without the filter: the 80-s run ends at -60.1 deg, fault") {
    auto off = base;
    off.loop.safety.enabled = false;
    const auto r = eval::run_protocol_segment(off, "ppo", rt::ReferenceProfile::paper_80s());
    REQUIRE(r.faulted);
    CHECK(r.fault.code == hal::FaultCode::pitch_limit);
    CHECK(r.samples.back().pitch_rad / kDeg == Approx(-60.1).margin(0.2));
  }
  SECTION("with the default filter: no fault, inside the envelope") {
    const auto r = eval::run_protocol_segment(base, "ppo", rt::ReferenceProfile::paper_80s());
    CHECK_FALSE(r.faulted);
    double worst = 0.0;
    std::uint64_t limited = 0;
    for (const auto& s : r.samples) {
      worst = std::max(worst, std::abs(s.truth_pitch_rad) / kDeg);
      limited += s.safety_limited ? 1 : 0;
    }
    CHECK(worst <= envelope_deg(base) + 1.0);
    CHECK(limited > 0);
  }
}

TEST_CASE("safety filter: the nominal protocol of the LQI is untouched", "[safety]") {
  // docs/safety.md's table has every controller; the LQI's 80-s run and its ±40° steps here.
  const auto c = sim_config();
  auto off = c;
  off.loop.safety.enabled = false;
  for (const auto& profile : {rt::ReferenceProfile::paper_80s(), rt::ReferenceProfile::step(40.0 * kDeg),
                              rt::ReferenceProfile::step(-40.0 * kDeg)}) {
    const auto on_run = eval::run_protocol_segment(c, "lqi", profile);
    const auto off_run = eval::run_protocol_segment(off, "lqi", profile);
    REQUIRE(on_run.samples.size() == off_run.samples.size());
    std::uint64_t limited = 0;
    double diff = 0.0;
    for (std::size_t i = 0; i < on_run.samples.size(); ++i) {
      limited += on_run.samples[i].safety_limited ? 1 : 0;
      diff = std::max(diff, std::abs(on_run.samples[i].voltage - off_run.samples[i].voltage));
    }
    CHECK(limited == 0);
    CHECK(diff == 0.0);
  }
}

TEST_CASE("safety filter: braking capacity is the integral of the worst-case deceleration", "[safety]") {
  // Midpoint rule on a_min(θ) = s·(κ_lo·k·U + g·sin θ) − b (s the heaviest beam's where the bracket is
  // positive, the lightest's where it is not): the closed form must agree, at 24 V and at 9 V (where the
  // bracket changes sign inside the range).
  rt::SafetyConfig sc;
  sc.envelope_min_rad = -40.0 * kDeg;
  sc.envelope_max_rad = 40.0 * kDeg;
  sc.absolute_error_rad_s2 = 0.1;
  for (const double volts : {24.0, 9.0}) {
    const rt::SafetyFilter f(sc, 0.002, volts);
    const double thrust = (1.0 - sc.voltage_shortfall) * sc.input_gain * volts;
    for (const double from_deg : {-80.0, -50.0, -10.0, 0.0, 20.0, 35.0}) {
      const double from = from_deg * kDeg;
      const double edge = sc.envelope_max_rad;
      const int n = 20000;
      double sum = 0.0;
      for (int i = 0; i < n; ++i) {
        const double th = from + (edge - from) * (i + 0.5) / n;
        const double x = thrust + sc.gravity * std::sin(th);
        const double s = x >= 0.0 ? 1.0 / (1.0 + sc.inertia_error) : 1.0 / (1.0 - sc.inertia_error);
        sum += (s * x - 0.3) * (edge - from) / n;
      }
      CHECK(f.braking_capacity(from, edge, 0.3) == Approx(sum).epsilon(1e-6));
    }
  }
}

TEST_CASE("safety filter: the first tick is already filtered", "[safety]") {
  // Issue 23: the first 50 ms after the loop was built ran unfiltered while the rate window filled. Now the
  // rate is bounded from the first tick (|ω| ≤ initial_rate_deg_s, carried forward on the model and
  // intersected with the growing window): a beam at rest 0.5° from the edge gets no +24 V in its first tick.
  rt::SafetyConfig sc;
  rt::SafetyFilter f(sc, 0.002, 24.0);
  CHECK_FALSE(f.ready());
  f.observe(sc.envelope_max_rad - 0.5 * kDeg, 0.0);
  REQUIRE(f.ready());
  CHECK(f.rate_error_bound_rad_s() == Approx(sc.initial_rate_rad_s));
  const auto r = f.filter(24.0, 0.0);
  CHECK(r.limited);
  CHECK(r.voltage < 12.0);
  // In the middle at rest the first tick passes (the nominal protocol's first voltages are unchanged).
  rt::SafetyFilter g(sc, 0.002, 24.0);
  g.observe(0.0, 0.0);
  CHECK_FALSE(g.filter(24.0, 0.0).limited);
  // From the second tick the window bound is used as well: never above the assumption, and down to the
  // window's once it is whole (q/T plus the model part; above q/T = 0.061 rad/s).
  double worst = 0.0;
  for (int k = 0; k < 100; ++k) {
    g.observe(0.0, 0.0);
    worst = std::max(worst, g.rate_error_bound_rad_s());
  }
  CHECK(worst <= sc.initial_rate_rad_s + 0.005);  // + a few ticks of model error before the window answers
  CHECK(g.rate_error_bound_rad_s() < 0.1);
  CHECK(g.rate_error_bound_rad_s() > 0.06);
}

TEST_CASE("safety filter: the imbalance interval holds the true imbalance and narrows", "[safety]") {
  // The set-membership estimate of the constant model error b: on plants with imbalance −0.5, 0, +0.3 and
  // J_p × 1.25 with 85 % voltage, under a PD law with a random voltage on top, the interval always contains
  // the plant's imbalance; on the rest phase of the nominal plant it narrows to a few hundredths.
  for (const double imbalance : {-0.5, 0.0, 0.3}) {
    for (const bool mismatch : {false, true}) {
      auto c = sim_config();
      if (mismatch) c = heavy_weak(c);
      c.sim.plant.imbalance = imbalance;
      auto backend = config::make_sim_backend(c);
      backend->configure();
      backend->activate();
      rt::SafetyFilter f(c.loop.safety, 0.002, 24.0);
      std::mt19937_64 rng(11);
      double u = 0.0;
      hal::Measurement m;
      bool held = true;
      for (int k = 0; k < 10000; ++k) {
        REQUIRE(backend->read(k * 0.002, m) == hal::IoStatus::ok);
        f.observe(m.pitch_rad, u);
        held = held && f.imbalance_low() <= imbalance + 1e-12 && imbalance <= f.imbalance_high() + 1e-12;
        const double noise = k < 5000 ? 0.0 : std::uniform_real_distribution<double>(-12.0, 12.0)(rng);
        u = std::clamp(-60.0 * m.pitch_rad - 20.0 * f.rate_estimate_rad_s() + noise, -24.0, 24.0);
        REQUIRE(backend->write(hal::Command{u}) == hal::IoStatus::ok);
      }
      WARN("imbalance " << imbalance << (mismatch ? ", J+25%, V-15%" : "") << ": [" << f.imbalance_low()
                        << ", " << f.imbalance_high() << "] after the rest and the random phase");
      CHECK(held);
      CHECK(f.imbalance_high() - f.imbalance_low() < 1.0);
      if (!mismatch && imbalance == 0.0) CHECK(f.imbalance_high() - f.imbalance_low() < 0.1);
    }
  }
}

TEST_CASE("safety filter: the rate estimate stays inside its error bound", "[safety]") {
  // On the mismatched plant, a voltage that changes every tick: |ω̂ − ω| ≤ the bound the filter uses.
  auto c = heavy_weak(sim_config());
  auto backend = config::make_sim_backend(c);
  backend->configure();
  backend->activate();
  auto* sim = dynamic_cast<hal::SimBackend*>(backend.get());
  REQUIRE(sim != nullptr);
  rt::SafetyFilter f(c.loop.safety, 0.002, 24.0);
  std::mt19937_64 rng(7);
  double u = 0.0;
  double worst_ratio = 0.0;
  hal::Measurement m;
  for (int k = 0; k < 5000; ++k) {
    REQUIRE(backend->read(k * 0.002, m) == hal::IoStatus::ok);
    f.observe(m.pitch_rad, u);
    if (f.ready()) {
      const double err = std::abs(f.rate_estimate_rad_s() - sim->plant().state().rate_rad_s);
      worst_ratio = std::max(worst_ratio, err / f.rate_error_bound_rad_s());
    }
    // Keep the beam near the middle with a random voltage around a PD law.
    u = std::clamp(-60.0 * m.pitch_rad + std::uniform_real_distribution<double>(-12.0, 12.0)(rng), -24.0,
                   24.0);
    REQUIRE(backend->write(hal::Command{u}) == hal::IoStatus::ok);
  }
  CHECK(worst_ratio > 0.0);
  CHECK(worst_ratio <= 1.0);
}

TEST_CASE("safety filter: the LQI's integrator holds while the filter holds its output back", "[safety]") {
  const auto c = sim_config();
  ctl::LqiController lqi(c.section<ctl::LqiParams>("lqi"));
  ctl::ControlInput in;
  in.reference_rad = 40.0 * kDeg;
  in.pitch_rad = 0.0;
  lqi.reset(in);
  ctl::ControlOutput out = lqi.update(in);
  in.applied_voltage = out.voltage;
  out = lqi.update(in);  // applied as asked: integrates
  const double before = lqi.integrator();
  in.applied_voltage = out.voltage - 5.0;  // held back by 5 V
  (void)lqi.update(in);
  CHECK(lqi.integrator() == before);
}

TEST_CASE("safety config: strict keys with file:line", "[safety][config]") {
  CHECK_THROWS_WITH(sim_config("safety: {envelope_deg: [-70, 50]}\n"),
                    Catch::Contains("safety.envelope_deg") && Catch::Contains("loop.pitch_limit_deg"));
  CHECK_THROWS_WITH(sim_config("safety: {envelope_deg: [10, 50]}\n"), Catch::Contains("must contain 0"));
  CHECK_THROWS_WITH(sim_config("safety: {inertia_error: 2}\n"), Catch::Contains("safety.inertia_error"));
  CHECK_THROWS_WITH(sim_config("safety: {relative_model_error: 0.3}\n"),
                    Catch::Contains("relative_model_error"));
  CHECK_THROWS_WITH(sim_config("safety: {absolute_model_error: 3}\n"),
                    Catch::Contains("safety.absolute_model_error") && Catch::Contains("cannot keep"));
  CHECK_THROWS_WITH(sim_config("safety: {enveloppe_deg: [-50, 50]}\n"), Catch::Contains("enveloppe_deg"));
  CHECK_THROWS_WITH(sim_config("safety: {envelope_deg: [-70, 50]}\n"), Catch::Contains("safety-test.yaml:"));
  const auto c = sim_config("safety: {envelope_deg: [-50, 45], rate_window_ms: 40}\n");
  CHECK(c.loop.safety.envelope_min_rad / kDeg == Approx(-50.0));
  CHECK(c.loop.safety.envelope_max_rad / kDeg == Approx(45.0));
  CHECK(c.loop.safety.rate_window_s == Approx(0.04));
  CHECK(c.loop.safety.pitch_quantum_rad == Approx(2.0 * std::numbers::pi / 2048.0));
}

TEST_CASE("safety filter on the aero2 backend: a hostile external controller through the emulated libhil",
          "[safety][aero2][daemon][external]") {
  // aero2d on the bench configuration through the emulated libhil, the controller a Python process through
  // the external-controller socket that asks for +24 V every update: held inside the envelope (2° inside the
  // backend's 50° trip by default), the interventions in status, telemetry and the recording.
  if (!std::filesystem::exists(std::filesystem::path(AERO2_BIN_DIR) / "aero2d")) {
    WARN("skipped: aero2d is not built");
    return;
  }
  test::TempDir dir;
  test::TelemetryReceiver telemetry;
  // The Aero 2's own current limits stay as configured (0.5 A continuous, i = u/36 ohm in the emulator): last
  // session's filter alternated between the voltage limits at the edge and tripped them, so this test had to
  // raise them; held smoothly, the beam needs about 9 V at the edge.
  std::string yaml = hil_test::bench_yaml("aero2");
  yaml.replace(yaml.find("controller: lqi\n"), 16, "controller: external\n");
  yaml += "controllers:\n  external:\n    socket: " + (dir.path() / "ext.sock").string() +
          "\n    period_ms: 10\n    command: [python3, " AERO2_SOURCE_DIR
          "/examples/external/hostile.py, --mode, plus]\n"
          "rt: {priority: 80, require: false}\n"
          "telemetry: {enabled: true, host: 127.0.0.1, port: " +
          std::to_string(telemetry.port()) +
          "}\ncontrol_socket: {path: " + (dir.path() / "ctl.sock").string() +
          "}\nrecord: {path: " + (dir.path() / "run.csv").string() + ", directory: " + dir.path().string() +
          "}\ndaemon: {state_directory: " + dir.path().string() + "}\n";
  std::ofstream(dir.path() / "bench.yaml") << yaml;
  test::DaemonOptions opt;
  opt.yaml = yaml;
  opt.env = {"AERO2_HIL_EMU_LOG=" + (dir.path() / "calls.log").string(), "AERO2_HIL_EMU_LOG_READS=0",
             "AERO2_HIL_EMU_CONFIG=" + (dir.path() / "bench.yaml").string()};
  test::DaemonProcess d(dir, opt);
  INFO(d.stderr_text());
  REQUIRE(d.wait_ready(dir.path() / "ctl.sock"));
  test::ControlClient client(dir.path() / "ctl.sock");
  // Uncommissioned on purpose (the arm gate of docs/bench.md): the filter is what is under test.
  const auto arm = client.request(R"({"cmd":"arm","force":true})");
  INFO(arm.dump());
  REQUIRE(arm["ok"] == true);
  const double envelope = 48.0;  // min(loop 60°, aero2 50°) − 2°
  double worst = 0.0;
  bool condition_seen = false;
  nlohmann::json st;
  const auto start = test::Clock::now();
  while (test::seconds_since(start) < 8.0) {
    st = client.request(R"({"cmd":"status"})");
    worst = std::max(worst, std::abs(st["pitch_deg"].get<double>()));
    if (st["conditions"].contains("safety")) condition_seen = true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  INFO(st.dump());
  const std::string shown = st["safety_interventions"].dump() + ", conditions " + st["conditions"].dump();
  WARN("aero2 backend, emulated libhil, hostile external +24 V: max |pitch| " << worst << " deg, " << shown);
  CHECK(st["state"] == "armed");
  CHECK(st["fault"].is_null());
  CHECK(worst > envelope - 5.0);  // it was driven to the edge
  CHECK(worst <= envelope + 1.0);
  CHECK(condition_seen);
  CHECK(st["safety_interventions"]["external"].get<std::uint64_t>() > 0);
  std::size_t limited = 0;
  for (const auto& j : telemetry.datagrams()) limited += j["aero2"].value("safety_limited", 0);
  CHECK(limited > 0);
  double took = 0.0;
  CHECK(d.terminate(SIGTERM, 20.0, took) == 0);
  std::ifstream csv(dir.path() / "run.csv");
  std::string header;
  std::getline(csv, header);
  CHECK(header.substr(header.rfind(',') + 1) == "safety_limited");
  std::size_t csv_limited = 0;
  for (std::string line; std::getline(csv, line);) csv_limited += line.back() == '1' ? 1 : 0;
  CHECK(csv_limited > 0);
}

TEST_CASE("safety filter: its cost per tick", "[safety][cost]") {
  // docs/safety.md "Cost": tick() with and without the filter, one run after the other in one process (on a
  // shared machine compare the ratio, not the numbers); LQI tracking the 80-s profile (the filter passes)
  // and the constant +24 V controller held at the edge (the filter bisects in most ticks).
  using Clock = std::chrono::steady_clock;
  const auto on = sim_config();
  auto off = on;
  off.loop.safety.enabled = false;
  off.loop.pitch_limit_rad = 3.0;  // unfiltered, the hostile controller holds the beam on its stop: no trip
  for (const bool hostile : {false, true}) {
    std::vector<double> with, without;
    for (const config::SystemConfig* c : {&on, static_cast<const config::SystemConfig*>(&off)}) {
      auto backend = config::make_sim_backend(*c);
      backend->configure();
      backend->activate();
      auto lqi = config::make_controller(*c, "lqi");
      HostileController push(Hostility::plus, 24.0, 58.0 * kDeg, 1);
      ctl::Controller* slots[] = {hostile ? static_cast<ctl::Controller*>(&push) : lqi.get()};
      rt::ControlLoop loop(c->loop, *backend, slots, 0);
      loop.request_arm(true);
      const auto profile = rt::ReferenceProfile::paper_80s();
      auto& out = c == &on ? with : without;
      for (std::uint64_t k = 0; k < 40000; ++k) {
        const auto t0 = Clock::now();
        (void)loop.tick(k, profile.value_at(static_cast<double>(k) * 0.002));
        out.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
      }
      backend->deactivate();
    }
    // The second half: the hostile case is at the edge by then (the filter acts in every tick).
    auto pct = [](std::vector<double> v, double p) {
      v.erase(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2));
      std::sort(v.begin(), v.end());
      return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
    };
    WARN((hostile ? "constant +24 V at the edge (filter acting)" : "LQI, 80-s profile (filter passing)")
         << ": tick() p50 " << pct(with, 0.5) << " us with, " << pct(without, 0.5) << " us without; p99 "
         << pct(with, 0.99) << " / " << pct(without, 0.99) << " us");
    CHECK(pct(with, 0.5) < pct(without, 0.5) + 20.0);  // a few µs on any machine; 20 µs is 1 % of a tick
  }
}
