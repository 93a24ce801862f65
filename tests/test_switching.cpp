// Controller switching under the virtual clock with every configured controller of configs/sim.yaml:
// the review's request stream (issue 10 item 1), the slew limit after a switch into the paper PPO policy
// (item 2), and a seeded torture test of random select/set_reference/arm/disarm streams.
//
// AERO2_SWITCH_SEQUENCES sets the number of torture sequences (default 20 for `make test`; the issue's
// acceptance run is AERO2_SWITCH_SEQUENCES=10000, see docs/protocol.md for its result).
#include <algorithm>
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <numbers>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Every controller of configs/sim.yaml (lqi, mpc, ppo: the paper policy) on the simulated plant, in the
// daemon's slot order, under the virtual clock.
struct SwitchBench {
  explicit SwitchBench(const char* file = AERO2_SOURCE_DIR "/configs/sim.yaml", double slew_v_per_s = -1.0)
      : config(config::load_system_config(file)) {
    if (slew_v_per_s >= 0.0) config.loop.switch_slew_v_per_s = slew_v_per_s;
    for (const auto& name : config::controller_names()) {
      // The daemon's set: "all" leaves the opt-in controllers (preview) out.
      const auto entry = config::find_controller(name);
      if (!config::controller_configured(config, name) || (entry && entry->opt_in)) continue;
      owned.push_back(config::make_controller(config, name));
      owned.back()->prepare(ctl::ExecutionMode::virtual_clock);
      ptrs.push_back(owned.back().get());
    }
    backend = config::make_backend(config);
    backend->configure();
    backend->activate();
    loop = std::make_unique<rt::ControlLoop>(config.loop, *backend, ptrs, slot("lqi"));
  }
  std::size_t slot(std::string_view name) const {
    for (std::size_t i = 0; i < ptrs.size(); ++i) {
      if (ptrs[i]->name() == name) return i;
    }
    throw std::runtime_error("no controller " + std::string(name));
  }
  // One tick; returns |true pitch| in degrees.
  double tick(double reference_deg) {
    loop->tick(k++, reference_deg * kDeg);
    const double p = loop->last().truth_pitch_rad;
    return std::abs(p) / kDeg;
  }

  config::SystemConfig config;
  std::vector<std::unique_ptr<ctl::Controller>> owned;
  std::vector<ctl::Controller*> ptrs;
  std::unique_ptr<hal::Backend> backend;
  std::unique_ptr<rt::ControlLoop> loop;
  std::uint64_t k = 0;
};

}  // namespace

TEST_CASE("issue 10: select ppo, 19 deg, then 1000 alternating mpc/lqi selects stay near the reference",
          "[switching]") {
  // The review's stream: arm; select ppo; set_reference 19; 2 s; then 1,000 pipelined selects alternating mpc
  // and lqi, one per tick (the daemon applied one per tick). Old code: the voltage froze at what PPO last
  // applied (each switch "bumplessly" repeated it) and the beam ran to 25.8 … 60°.
  SwitchBench b;
  b.loop->request_arm(true);
  b.loop->request_select(b.slot("ppo"));
  double peak = 0.0;
  for (int i = 0; i < 1000; ++i) peak = std::max(peak, b.tick(19.0));
  for (int i = 0; i < 1000; ++i) {
    b.loop->request_select(b.slot(i % 2 == 0 ? "mpc" : "lqi"));
    peak = std::max(peak, b.tick(19.0));
  }
  for (int i = 0; i < 2500; ++i) peak = std::max(peak, b.tick(19.0));
  std::printf("alternating selects after ppo: peak |pitch| %.2f deg\n", peak);
  CHECK(b.loop->state() == rt::LoopState::armed);
  CHECK(peak <= 19.0 + 5.0);
}

TEST_CASE("a switch into the paper PPO policy moves the voltage by at most the slew limit per tick",
          "[switching]") {
  // The review saw a median jump of 10–14 V and up to 48 V in one tick. configs/sim.yaml's default limit.
  SwitchBench b;
  const double slew = b.config.loop.switch_slew_v_per_s;
  REQUIRE(slew > 0.0);
  const double step = slew * b.config.loop.base_period_s;
  b.loop->request_arm(true);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ref(-30.0, 30.0);
  int switches = 0;
  int limited_switches = 0;
  double worst_step = 0.0;
  double worst_unlimited_jump = 0.0;  // what the policy asked for at the switch tick
  for (int s = 0; s < 40; ++s) {
    const double r = ref(rng);
    for (int i = 0; i < 600; ++i) b.tick(r);  // 1.2 s on LQI
    b.loop->request_select(b.slot("ppo"));
    double before = b.loop->last().voltage;
    bool limited_any = false;
    for (int i = 0; i < 300; ++i) {
      b.tick(r);
      const auto& smp = b.loop->last();
      if (i == 0) REQUIRE(b.loop->active_slot() == b.slot("ppo"));  // at rest on LQI: never refused
      const double du = std::abs(smp.voltage - before);
      if (i == 0)
        worst_unlimited_jump = std::max(worst_unlimited_jump, std::abs(smp.controller_voltage - before));
      if (smp.slew_limited || i == 0) {
        worst_step = std::max(worst_step, du);
        CHECK(du <= step + 1e-9);
      }
      limited_any = limited_any || smp.slew_limited;
      if (!smp.slew_limited) break;  // caught up: the policy's own output from here
      before = smp.voltage;
    }
    ++switches;
    if (limited_any) ++limited_switches;
    // Back to LQI, asked again while the select guard refuses it (the PPO braking at the limit in a swing),
    // so that every round is a switch from LQI.
    for (int i = 0; i < 2000 && b.loop->active_slot() != b.slot("lqi"); ++i) {
      b.loop->request_select(b.slot("lqi"));
      b.tick(r);
    }
    REQUIRE(b.loop->active_slot() == b.slot("lqi"));
  }
  std::printf(
      "%d switches into ppo: %d slew-limited, largest step %.3f V (limit %.3f V/tick), largest "
      "requested jump %.2f V\n",
      switches, limited_switches, worst_step, step, worst_unlimited_jump);
  CHECK(b.loop->state() == rt::LoopState::armed);
  CHECK(limited_switches > switches / 2);  // the policy does jump: the limit is what holds it
}

TEST_CASE("the switching keys: 0 disables each limit, a negative value names file, line and key",
          "[switching][config]") {
  const std::pair<const char*, double rt::LoopConfig::*> keys[] = {
      {"switch_slew_v_per_s", &rt::LoopConfig::switch_slew_v_per_s},
      {"switch_max_rate_deg_s", &rt::LoopConfig::switch_max_rate_rad_s},
      {"switch_max_braking_rate_deg_s", &rt::LoopConfig::switch_max_braking_rate_rad_s}};
  for (const auto& [key, member] : keys) {
    INFO(key);
    const std::string base = std::string("controller: lqi\nloop:\n  base_period_ms: 2\n  ") + key + ": ";
    CHECK(config::load_system_config_string(base + "3\n", "on.yaml").loop.*member > 0.0);
    CHECK(config::load_system_config_string(base + "0\n", "off.yaml").loop.*member == 0.0);
    try {
      (void)config::load_system_config_string(base + "-5\n", "bad.yaml");
      FAIL("accepted a negative limit");
    } catch (const std::exception& e) {
      const std::string what = e.what();
      INFO(what);
      CHECK(what.find("bad.yaml:4") != std::string::npos);
      CHECK(what.find(key) != std::string::npos);
    }
  }
}

namespace {

// One seeded sequence: 10 s of random requests at up to one per tick (select, set_reference, arm, disarm),
// as the control socket would hand them to the loop, after 0.5 s of settling at 0° on LQI. The requests do
// not depend on the plant, so the same schedule can be replayed with one controller alone.
struct Request {
  enum class Kind : std::uint8_t { select, reference, arm, disarm };
  int tick = 0;  // applied before this tick of the 5,000
  Kind kind = Kind::select;
  std::size_t slot = 0;
  double reference_deg = 0.0;
};

constexpr int kSettleTicks = 250;
constexpr int kSequenceTicks = 5000;  // 10 s at 2 ms

std::vector<Request> make_sequence(const SwitchBench& b, std::uint32_t seed, bool with_ppo) {
  std::mt19937 rng(seed);
  std::vector<Request> out;
  // Rate: from one request per tick to one per 200 ms, per sequence.
  const double rates[] = {1.0, 0.5, 0.1, 0.01};
  const double p = rates[rng() % 4];
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> ref(-40.0, 40.0);
  int rearm_at = -1;  // a disarm is a blip: re-armed 2–20 ms later (see below)
  std::uniform_int_distribution<int> blip(1, 10);
  for (int i = 0; i < kSequenceTicks; ++i) {
    if (i == rearm_at) out.push_back({i, Request::Kind::arm, 0, 0.0});
    if (unit(rng) < p) {
      const double kind = unit(rng);
      if (kind < 0.6) {
        std::size_t slot = rng() % b.ptrs.size();
        // The strict run switches between the paper's LQI and MPC only.
        if (!with_ppo && (slot == b.slot("ppo") || slot == b.slot("fast"))) slot = b.slot("lqi");
        out.push_back({i, Request::Kind::select, slot, 0.0});
      } else if (kind < 0.85) {
        out.push_back({i, Request::Kind::reference, 0, ref(rng)});
      } else if (kind < 0.93) {
        out.push_back({i, Request::Kind::arm, 0, 0.0});
      } else {
        // Disarmed, the beam swings freely (0 V, almost no damping): a disarm in mid-swing can carry it
        // anywhere its energy allows, which no controller produces. Re-armed shortly after, the controller
        // takes over the beam as it is — what the envelope is about.
        out.push_back({i, Request::Kind::disarm, 0, 0.0});
        rearm_at = i + blip(rng);
      }
    }
  }
  return out;
}

struct RunResult {
  double peak_deg = 0.0;     // largest |true pitch| over the 10 s
  double max_ref_deg = 0.0;  // largest |r| requested
  bool faulted = false;
  int requests = 0;
  std::vector<bool> used;            // per slot: ran while armed at some tick
  double mpc_disturbance_deg = 0.0;  // largest |d̂| of the MPC's observer (tracking or running)
  // Who made the peak: the controller in charge at its tick, the tick it took over (or was first armed)
  // and the tick of the last arm before the peak (diagnosis of a sequence beyond its bound).
  std::string peak_controller;
  int peak_tick = 0;
  int peak_owner_since = 0;
  int peak_last_arm = 0;
};

constexpr std::size_t kSwitched = static_cast<std::size_t>(-1);

// Plays the schedule. alone == kSwitched: as requested; otherwise slot `alone` runs the whole sequence (its
// select requests are ignored; references, arms and disarms are the same), on the same plant seed.
RunResult play(SwitchBench& b, const std::vector<Request>& seq, std::size_t alone = kSwitched,
               bool trace = false) {
  RunResult res;
  res.used.assign(b.ptrs.size(), false);
  const std::size_t first = alone == kSwitched ? b.slot("lqi") : alone;
  b.loop->request_arm(true);
  b.loop->request_select(first);
  double r = 0.0;
  const auto* mpc = dynamic_cast<const ctl::MpcController*>(b.ptrs[b.slot("mpc")]);
  for (int i = 0; i < kSettleTicks; ++i) b.tick(r);  // the daemon starts at 0°
  std::size_t next = 0;
  std::size_t owner = b.loop->last().controller_slot;
  int owner_since = 0;
  int last_arm = 0;
  bool was_armed = true;
  for (int i = 0; i < kSequenceTicks; ++i) {
    for (; next < seq.size() && seq[next].tick == i; ++next) {
      const Request& q = seq[next];
      ++res.requests;
      switch (q.kind) {
        case Request::Kind::select:
          if (alone == kSwitched) b.loop->request_select(q.slot);
          break;
        case Request::Kind::reference:
          r = q.reference_deg;
          break;
        case Request::Kind::arm:
          b.loop->request_arm(true);
          break;
        case Request::Kind::disarm:
          b.loop->request_arm(false);
          break;
      }
    }
    res.max_ref_deg = std::max(res.max_ref_deg, std::abs(r));
    const double pitch = b.tick(r);
    const auto& smp = b.loop->last();
    if (smp.state == rt::LoopState::armed) res.used[smp.controller_slot] = true;
    if (trace) {
      std::printf("%5d r %6.1f th %6.1f u %6.2f cu %6.2f %s %s%s\n", i, r, smp.truth_pitch_rad / kDeg,
                  smp.voltage, smp.controller_voltage,
                  std::string(b.ptrs[smp.controller_slot]->name()).c_str(), rt::to_string(smp.state),
                  smp.slew_limited ? " slew" : "");
      if (mpc != nullptr) {
        const auto& x = mpc->state_estimate();
        std::printf("      mpc x_hat %.2f deg %.2f deg/s d %.2f deg\n", x(0) / kDeg, x(1) / kDeg,
                    x(2) / kDeg);
      }
    }
    if (smp.controller_slot != owner) {
      owner = smp.controller_slot;
      owner_since = i;
    }
    if (smp.state == rt::LoopState::armed && !was_armed) last_arm = i;
    was_armed = smp.state == rt::LoopState::armed;
    if (pitch > res.peak_deg) {
      res.peak_deg = pitch;
      res.peak_tick = i;
      res.peak_controller = b.ptrs[owner]->name();
      res.peak_owner_since = owner_since;
      res.peak_last_arm = last_arm;
    }
    if (mpc != nullptr)
      res.mpc_disturbance_deg = std::max(res.mpc_disturbance_deg, std::abs(mpc->state_estimate()(2)) / kDeg);
    if (b.loop->state() == rt::LoopState::faulted) {
      res.faulted = true;
      break;
    }
  }
  return res;
}

// A switched sequence against its envelope: the peak each controller it used produces alone on the same
// schedule (a fresh bench each: same plant seed, same start).
struct TortureResult {
  RunResult switched;
  double envelope_deg = 0.0;  // max over the used controllers of their peak alone (0: not needed)
  std::string envelope_by;    // the controller whose peak it is, and on what ("schedule" or "step")
  bool envelope_run = false;  // the literal bound failed, so the envelope was measured
  double bound_deg = 0.0;     // max(envelope, max|r|) + margin
  bool alone_faulted = false;
};

constexpr double kMarginDeg = 5.0;

// The largest |θ| slot produces alone on a step from rest at `from` to `to` (3 s to settle, 5 s after).
double step_peak(std::size_t slot, double from_deg, double to_deg) {
  SwitchBench b;
  b.loop->request_arm(true);
  b.loop->request_select(slot);
  for (int i = 0; i < 1500; ++i) b.tick(from_deg);
  double peak = 0.0;
  for (int i = 0; i < 2500; ++i) peak = std::max(peak, b.tick(to_deg));
  return peak;
}

TortureResult torture_sequence(std::uint32_t seed, bool with_ppo) {
  TortureResult t;
  std::vector<Request> seq;
  {
    SwitchBench b;
    seq = make_sequence(b, seed, with_ppo);
    t.switched = play(b, seq);
  }
  t.bound_deg = t.switched.max_ref_deg + kMarginDeg;
  // Within max|r| + margin the envelope cannot matter (the bound is max(envelope, max|r|) + margin): the
  // alone runs are only made when the literal bound is exceeded.
  if (!t.switched.faulted && t.switched.peak_deg <= t.bound_deg) return t;
  t.envelope_run = true;
  // The references' range: the largest reference change the sequence can ask for is between its extremes.
  double lo = 0.0;
  double hi = 0.0;
  for (const Request& q : seq) {
    if (q.kind != Request::Kind::reference) continue;
    lo = std::min(lo, q.reference_deg);
    hi = std::max(hi, q.reference_deg);
  }
  for (std::size_t slot = 0; slot < t.switched.used.size(); ++slot) {
    if (!t.switched.used[slot]) continue;
    SwitchBench b;
    const std::string name(b.ptrs[slot]->name());
    const RunResult a = play(b, seq, slot);
    t.alone_faulted = t.alone_faulted || a.faulted;
    if (a.peak_deg > t.envelope_deg) {
      t.envelope_deg = a.peak_deg;
      t.envelope_by = name + " on the schedule";
    }
    // The states a controller reaches by itself include those of the largest reference change of the
    // sequence, which it may meet in the switched run after a takeover below the select guard's rate
    // (seed 1400: the MPC takes over at −30°, −30°/s with r = −39.1° and overshoots by 5.9°, as it
    // overshoots a 78° step by 7.8° alone).
    for (const auto& [from, to] : {std::pair{lo, hi}, std::pair{hi, lo}}) {
      const double p = step_peak(slot, from, to);
      if (p > t.envelope_deg) {
        t.envelope_deg = p;
        t.envelope_by = name + " on a step " + std::to_string(std::lround(from)) + " -> " +
                        std::to_string(std::lround(to)) + " deg";
      }
    }
  }
  t.bound_deg = std::max(t.envelope_deg, t.switched.max_ref_deg) + kMarginDeg;
  return t;
}

// Regression tests of the switching defects found by tracing the torture's worst seeds (issue 10). Each
// replays its seed with every controller among the targets (what the review's daemon allows).
TEST_CASE("torture seed 1003: the MPC's tracked estimate stays on the beam across off-grid switches",
          "[switching][mpc]") {
  // Tracking restarted the MPC observer's 20-ms grid at the switch tick while its estimate was valid at
  // another grid point (its last update's prediction when deselected, the last tracked grid point when
  // selected again). On a moving beam each such misalignment is an innovation that the weakly observable
  // split between pitch and output disturbance turns into degrees of d̂: 9.9° in this sequence, and the
  // MPC aims its model at r − d̂. Allowed: the linear model's own error at the run's largest pitch
  // (θ − sin θ) plus 2° (encoder quantisation: the MPC alone on a ±15° swing estimates up to 1.1°).
  SwitchBench b;
  const RunResult r = play(b, make_sequence(b, 1003, true));
  const double peak = r.peak_deg * kDeg;
  const double allowed = (peak - std::sin(peak)) / kDeg + 2.0;
  std::printf("seed 1003: MPC |d| <= %.2f deg (allowed %.2f), peak %.2f deg\n", r.mpc_disturbance_deg,
              allowed, r.peak_deg);
  CHECK_FALSE(r.faulted);
  CHECK(r.mpc_disturbance_deg <= allowed);
}

TEST_CASE("torture seeds 1009 and 1020: a takeover of a fast beam stays within max|r| + 5 deg",
          "[switching]") {
  // 1020: the paper PPO drives the beam at 60°/s towards r = 31.7°, LQI takes over at 14°. The slew limit
  // after the switch held LQI's braking back for 240 ms (+24 V → −24 V at 200 V/s), and the integrator,
  // back-calculated from the PPO's +16 V, weakened it: 38.7–40.5° against LQI's 32.2° alone. 1009: the MPC
  // took over with a tracked disturbance of 5.3° and held the PPO's −24 V for its first period: 35.7–36.6°.
  for (const std::uint32_t seed : {1009U, 1020U}) {
    SwitchBench b;
    const RunResult r = play(b, make_sequence(b, seed, true));
    INFO("seed " << seed << ": peak " << r.peak_deg << " deg, max |r| " << r.max_ref_deg << " deg");
    CHECK_FALSE(r.faulted);
    CHECK(r.peak_deg <= r.max_ref_deg + kMarginDeg);
  }
}

TEST_CASE("torture seed 1237: a select is refused while the beam turns faster than the guard allows",
          "[switching][mpc]") {
  // The paper PPO and the time-optimal controller drove the beam to 62°/s at 18° towards r = 38.1°, and the
  // MPC took over at that rate: its soft braking (−14 V, where it brakes an 80° step of its own from
  // 58.7°/s at most) carried the beam to 47.67° against 41.65°, the most any controller it used reaches alone
  // on the same schedule (bound 46.65°). With the guard (loop.switch_max_rate_deg_s, 40°/s) that select is
  // refused and the controller in charge finishes its manoeuvre: 43.8°.
  SwitchBench b;
  const double guard = b.config.loop.switch_max_rate_rad_s;
  REQUIRE(guard > 0.0);
  const RunResult r = play(b, make_sequence(b, 1237, true));
  std::printf("seed 1237: peak %.2f deg, max |r| %.2f deg, %u selects refused\n", r.peak_deg, r.max_ref_deg,
              b.loop->last().select_refusals);
  CHECK_FALSE(r.faulted);
  CHECK(b.loop->last().select_refusals > 0);
  CHECK(r.peak_deg <= 41.65 + kMarginDeg);  // the schedule envelope (the PPO alone) + the margin
  CHECK(b.loop->last().refused_select_rate_rad_s != 0.0);
}

TEST_CASE("the select guard refuses above its rate, takes the same select below it, and 0 turns it off",
          "[switching]") {
  for (const double guard_deg_s : {40.0, 0.0}) {
    SwitchBench b;
    b.config.loop.switch_max_rate_rad_s = guard_deg_s * kDeg;
    b.loop = std::make_unique<rt::ControlLoop>(b.config.loop, *b.backend, b.ptrs, b.slot("lqi"));
    b.loop->request_arm(true);
    for (int i = 0; i < 1500; ++i) b.tick(-30.0);  // at rest at −30°
    // A 60° step on LQI: it passes 0° at ≈ 55°/s (faster than 40°/s for ≈ 0.4 s).
    double prev = b.loop->last().truth_pitch_rad;
    double rate = 0.0;
    int i = 0;
    for (; i < 1000 && std::abs(rate) < 50.0 * kDeg; ++i) {
      b.tick(30.0);
      rate = (b.loop->last().truth_pitch_rad - prev) / b.config.loop.base_period_s;
      prev = b.loop->last().truth_pitch_rad;
    }
    REQUIRE(std::abs(rate) >= 50.0 * kDeg);
    b.loop->request_select(b.slot("mpc"));
    b.tick(30.0);
    if (guard_deg_s > 0.0) {
      CHECK(b.loop->active_slot() == b.slot("lqi"));
      CHECK(b.loop->last().select_refusals == 1);
      CHECK(std::abs(b.loop->last().refused_select_rate_rad_s) > 40.0 * kDeg);
      for (int k = 0; k < 1500; ++k) b.tick(30.0);  // settled: the same select is taken
      b.loop->request_select(b.slot("mpc"));
      b.tick(30.0);
      CHECK(b.loop->active_slot() == b.slot("mpc"));
      CHECK(b.loop->last().select_refusals == 1);
    } else {
      CHECK(b.loop->active_slot() == b.slot("mpc"));
      CHECK(b.loop->last().select_refusals == 0);
    }
  }
}

TEST_CASE("torture seed 3114: a select is refused while the controller in charge brakes at the limit",
          "[switching][mpc]") {
  // A disarm and re-arm on the paper PPO (its first output −24 V, whatever the state) carried the beam 4.6°
  // past r = −32.7° and away from it at 25°/s, below the 40°/s guard. The MPC took over, braked at +6 V
  // where the PPO in charge was braking at +24 V, and stopped at −43.87°: 1.8° beyond the bound, the MPC's
  // own step 13° → −33° (37.09°) + 5°. No controller can brake harder than at the voltage limit, so the
  // stricter limit while the one in charge does (loop.switch_max_braking_rate_deg_s, 15°/s) refuses that
  // takeover and the PPO stops the beam itself.
  const TortureResult t = torture_sequence(3114, true);
  std::printf("seed 3114: peak %.2f deg, bound %.2f deg\n", t.switched.peak_deg, t.bound_deg);
  CHECK_FALSE(t.switched.faulted);
  CHECK(t.switched.peak_deg <= t.bound_deg);
  // The same sequence without the stricter limit reproduces the defect (the test can fail).
  SwitchBench b;
  b.config.loop.switch_max_braking_rate_rad_s = 0.0;
  b.loop = std::make_unique<rt::ControlLoop>(b.config.loop, *b.backend, b.ptrs, b.slot("lqi"));
  const RunResult without = play(b, make_sequence(b, 3114, true));
  std::printf("seed 3114 without the braking limit: peak %.2f deg\n", without.peak_deg);
  CHECK(without.peak_deg > t.bound_deg);
}

TEST_CASE("while the controller in charge brakes at the voltage limit the guard refuses at its stricter rate",
          "[switching]") {
  // The paper PPO policy (bang-bang) swings the beam from −30° to +30°: it accelerates at +24 V, then brakes
  // at −24 V. At 20–35°/s (slower than the 40°/s guard, faster than the 15°/s braking limit) the MPC is
  // selected: while the PPO accelerates (taken), while it brakes at the limit (refused), and while it brakes
  // with the braking limit off (taken).
  struct Case {
    bool braking;  // select while the PPO brakes (else while it accelerates)
    double braking_limit_deg_s;
    bool taken;
  };
  for (const Case& c : {Case{false, 15.0, true}, Case{true, 15.0, false}, Case{true, 0.0, true}}) {
    SwitchBench b;
    b.config.loop.switch_max_braking_rate_rad_s = c.braking_limit_deg_s * kDeg;
    b.loop = std::make_unique<rt::ControlLoop>(b.config.loop, *b.backend, b.ptrs, b.slot("lqi"));
    b.loop->request_arm(true);
    for (int i = 0; i < 1500; ++i) b.tick(-30.0);  // at rest at −30° on LQI
    b.loop->request_select(b.slot("ppo"));
    for (int i = 0; i < 500; ++i) b.tick(-30.0);  // the paper PPO holds it (after the slew limit)
    REQUIRE(b.loop->active_slot() == b.slot("ppo"));
    std::vector<double> pitch{b.loop->last().truth_pitch_rad};
    const std::size_t window = 10;  // 20 ms, the guard's window
    bool found = false;
    double rate = 0.0;
    for (int i = 0; i < 1500 && !found; ++i) {
      b.tick(30.0);
      pitch.push_back(b.loop->last().truth_pitch_rad);
      if (pitch.size() <= window) continue;
      rate = (pitch.back() - pitch[pitch.size() - 1 - window]) /
             (static_cast<double>(window) * b.config.loop.base_period_s);
      const double u = b.loop->last().voltage;
      const bool at_limit = std::abs(u) >= 0.999 * b.config.loop.voltage_limit;
      const bool brakes = u * rate < 0.0;
      found = rate >= 20.0 * kDeg && rate <= 35.0 * kDeg && at_limit && brakes == c.braking;
    }
    INFO((c.braking ? "braking" : "accelerating")
         << ", braking limit " << c.braking_limit_deg_s << " deg/s, rate " << rate / kDeg << " deg/s");
    REQUIRE(found);
    b.loop->request_select(b.slot("mpc"));
    b.tick(30.0);
    CHECK((b.loop->active_slot() == b.slot("mpc")) == c.taken);
    CHECK(b.loop->last().select_refusals == (c.taken ? 0U : 1U));
    CHECK(b.loop->last().refused_select_braking == !c.taken);
  }
}

// AERO2_SWITCH_TRACE=SEED prints that sequence tick by tick (diagnosis of a failing seed);
// AERO2_SWITCH_WITH_PPO=1 includes ppo and fast among the targets, AERO2_SWITCH_ALONE=NAME plays the same
// schedule with that controller alone.
TEST_CASE("switching torture: trace one seed", "[.switch_trace]") {
  const char* env = std::getenv("AERO2_SWITCH_TRACE");
  if (env == nullptr) return;
  SwitchBench b;
  const bool with_ppo = std::getenv("AERO2_SWITCH_WITH_PPO") != nullptr;
  const auto seq = make_sequence(b, static_cast<std::uint32_t>(std::atoi(env)), with_ppo);
  const char* alone = std::getenv("AERO2_SWITCH_ALONE");
  const auto r = play(b, seq, alone != nullptr ? b.slot(alone) : kSwitched, true);
  std::printf(
      "peak %.2f deg, max |r| %.2f deg, faulted %d; at the peak (tick %d) %s in charge since tick %d, "
      "last armed at tick %d\n",
      r.peak_deg, r.max_ref_deg, r.faulted ? 1 : 0, r.peak_tick, r.peak_controller.c_str(),
      r.peak_owner_since, r.peak_last_arm);
}

int env_int(const char* name, int fallback) {
  const char* env = std::getenv(name);
  if (env == nullptr || *env == '\0') return fallback;
  return std::atoi(env);
}

// AERO2_SWITCH_SEQUENCES (default 20) sequences from seed 1000 + AERO2_SWITCH_SEED_OFFSET (default 0), so
// that a long run can be split over processes.
void run_torture(bool with_ppo) {
  const int n = std::max(1, env_int("AERO2_SWITCH_SEQUENCES", 20));
  const int offset = std::max(0, env_int("AERO2_SWITCH_SEED_OFFSET", 0));
  double worst = -1e9;  // largest switched peak − bound
  std::uint32_t worst_seed = 0;
  double worst_literal = -1e9;  // largest switched peak − (max|r| + margin)
  std::uint32_t worst_literal_seed = 0;
  int faults = 0;
  int beyond = 0;
  int enveloped = 0;  // beyond max|r| + margin, within the envelope
  long requests = 0;
  const auto started = std::chrono::steady_clock::now();
  for (int s = 0; s < n; ++s) {
    const auto seed = static_cast<std::uint32_t>(1000 + offset + s);
    const TortureResult t = torture_sequence(seed, with_ppo);
    requests += t.switched.requests;
    if (t.switched.faulted) ++faults;
    const double literal = t.switched.peak_deg - (t.switched.max_ref_deg + kMarginDeg);
    if (literal > worst_literal) {
      worst_literal = literal;
      worst_literal_seed = seed;
    }
    const double margin = t.switched.peak_deg - t.bound_deg;
    if (margin > worst) {
      worst = margin;
      worst_seed = seed;
    }
    if (t.envelope_run) {
      std::printf("  seed %u: peak %.2f deg > max|r| %.2f + %.0f deg; alone: %s %.2f deg%s -> %s\n", seed,
                  t.switched.peak_deg, t.switched.max_ref_deg, kMarginDeg, t.envelope_by.c_str(),
                  t.envelope_deg, t.alone_faulted ? " (faulted alone)" : "",
                  t.switched.faulted || margin > 0.0 ? "BEYOND" : "within its envelope");
      std::fflush(stdout);
    }
    if (t.switched.faulted || margin > 0.0) {
      ++beyond;
      FAIL_CHECK("seed " << seed << ": switched peak " << t.switched.peak_deg << " deg, max |r| "
                         << t.switched.max_ref_deg << " deg, envelope (alone) " << t.envelope_deg << " deg ("
                         << t.envelope_by << "), bound " << t.bound_deg << " deg, faulted "
                         << t.switched.faulted << "; at the peak (tick " << t.switched.peak_tick << ") "
                         << t.switched.peak_controller << " in charge since tick "
                         << t.switched.peak_owner_since << ", last armed at tick "
                         << t.switched.peak_last_arm);
    } else if (t.envelope_run) {
      ++enveloped;
    }
    if ((s + 1) % 25 == 0) {
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
      std::printf(
          "  %d sequences (seeds %d-%u): worst peak - bound %.2f deg (seed %u), worst peak - max|r| - %.0f = "
          "%.2f deg (seed %u), %d beyond, %d faults, %.1f s wall per sequence\n",
          s + 1, 1000 + offset, seed, worst, worst_seed, kMarginDeg, worst_literal, worst_literal_seed,
          beyond, faults, wall / (s + 1));
      std::fflush(stdout);
    }
  }
  std::printf(
      "switching torture (%s): %d sequences of 10 s from seed %d, %ld requests; worst peak - "
      "max(envelope, max|r|) - %.0f = %.2f deg (seed %u); worst peak - max|r| - %.0f = %.2f deg (seed %u); "
      "%d beyond max|r| + %.0f but within their envelope, %d beyond the bound, %d faults\n",
      with_ppo ? "lqi, mpc, ppo, fast" : "lqi, mpc", n, 1000 + offset, requests, kMarginDeg, worst,
      worst_seed, kMarginDeg, worst_literal, worst_literal_seed, enveloped, kMarginDeg, beyond, faults);
  CHECK(faults == 0);
  CHECK(beyond == 0);
}

}  // namespace

TEST_CASE(
    "switching torture: random select/set_reference/arm/disarm streams stay in the controllers' envelope",
    "[switching][torture]") {
  run_torture(false);
}

TEST_CASE("switching torture including the paper PPO policy and fast", "[switching][torture]") {
  run_torture(true);
}
