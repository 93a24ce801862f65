// The identification experiment (issue 24, Deliver 1 and 4; docs/daemon.md "The identification experiment"):
// the `identification:` section's strict parsing, the plans' tick → voltage maps, the `identify` controller
// under the loop and its safety filter, and aero2d's `identify` command on the simulated plant and on the
// aero2 backend through the emulated libhil.
#include <algorithm>
#include <catch2/catch.hpp>
#include <cmath>
#include <fstream>
#include <map>
#include <numbers>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "aero2/config/file_hash.hpp"
#include "aero2/controllers/excitation_plan.hpp"
#include "aero2/controllers/identification_controller.hpp"
#include "aero2/daemon/commissioning.hpp"
#include "aero2/eval/identification_run.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/system_config.hpp"
#include "emulated_hil/hil_test_support.hpp"
#include "test_daemon_harness.hpp"

using namespace aero2;

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

std::string error_for(const std::string& yaml) {
  try {
    (void)config::load_system_config_string(yaml, "/tmp/ident.yaml");
  } catch (const config::ConfigError& e) {
    return e.what();
  }
  return "";
}

// A plan section under identification.plans.p (line 3 is the plan's first key).
std::string plan_yaml(const std::string& keys, const std::string& before = "") {
  return before + "identification:\n  plans:\n    p:\n" + keys;
}

// A CSV recording of aero2d: the header's columns by name, and every row.
struct Csv {
  std::map<std::string, std::size_t> column;
  std::vector<std::vector<std::string>> rows;
  const std::string& at(std::size_t row, const std::string& name) const {
    return rows[row].at(column.at(name));
  }
  double number(std::size_t row, const std::string& name) const { return std::stod(at(row, name)); }
};

Csv read_csv(const std::filesystem::path& path) {
  Csv csv;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::stringstream header(line);
  std::string name;
  for (std::size_t i = 0; std::getline(header, name, ','); ++i) csv.column[name] = i;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream row(line);
    std::string cell;
    while (std::getline(row, cell, ',')) cells.push_back(cell);
    csv.rows.push_back(std::move(cells));
  }
  return csv;
}

nlohmann::json read_json(const std::filesystem::path& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in, nullptr, false);
}

}  // namespace

TEST_CASE("identification: without the section there is the paper's plan, 104 s of 0..±7.5 V",
          "[identification][config]") {
  const auto c = config::load_system_config_string("controller: lqi\n", "/tmp/ident.yaml");
  REQUIRE(c.section<ctl::IdentifySettings>("identify").plans.plans.size() == 1);
  CHECK(c.section<ctl::IdentifySettings>("identify").plans.default_plan == "paper");
  const auto& paper = c.section<ctl::IdentifySettings>("identify").plans.plans[0];
  CHECK(paper.kind == ctl::ExcitationKind::steps);
  CHECK_FALSE(paper.closed_loop);
  CHECK(paper.levels_v == std::vector<double>{0, 1.5, 3, 4.5, 6, 7.5, 0, -1.5, -3, -4.5, -6, -7.5, 0});
  const ctl::ExcitationPlan plan(paper, c.loop.base_period_s);
  CHECK(plan.ticks() == 52000);  // 13 levels of 8 s at 2 ms
  CHECK(plan.duration_s() == Approx(104.0));
  CHECK(plan.duration_s() <= 120.0);
  // `controller:` cannot name the experiment; aero2-eval's "all" and the registry's list leave it out.
  const auto names = config::controller_names();
  CHECK(std::find(names.begin(), names.end(), "identify") == names.end());
  CHECK_THAT(error_for("controller: identify\n"),
             Catch::Contains("controller") && Catch::Contains("must be one of"));
  const auto all = config::build_controller_set(c, config::ControllerChoice::named("all"),
                                                ctl::ExecutionMode::virtual_clock);
  CHECK_FALSE(all.slot_of("identify"));
  const auto daemon_set =
      config::build_controller_set(c, {"all", "lqi", true, true}, ctl::ExecutionMode::virtual_clock);
  REQUIRE(daemon_set.slot_of("identify"));
}

TEST_CASE("identification: every bad plan stops the start with file, line and key",
          "[identification][config]") {
  struct Case {
    std::string yaml, where, key, message;
  };
  const std::vector<Case> cases{
      {plan_yaml("      levels_v: [0, 30]\n"), "/tmp/ident.yaml:4:", "identification.plans.p.levels_v",
       "every level must be within ±loop.voltage_limit (24 V)"},
      {plan_yaml("      levels_v: [0, 0]\n"), "/tmp/ident.yaml:4:", "identification.plans.p.levels_v",
       "not excited: every level is 0 V"},
      {plan_yaml("      level_s: 0.003\n"), "/tmp/ident.yaml:4:", "identification.plans.p.level_s",
       "whole numbers of base periods (2 ms"},
      {plan_yaml("      levels_v: [0, 1]\n      durations_s: [1]\n"), "/tmp/ident.yaml:5:",
       "identification.plans.p.durations_s", "needs one duration per level (2 levels, 1 durations)"},
      {plan_yaml("      level_s: 1\n      durations_s: [1]\n"),
       "/tmp/ident.yaml:5:", "identification.plans.p.durations_s", "not both"},
      {plan_yaml("      kind: steps\n      amplitude_v: 2\n"),
       "/tmp/ident.yaml:5:", "identification.plans.p.amplitude_v", "not a key of a steps plan"},
      {plan_yaml("      set_point_deg: 10\n"), "/tmp/ident.yaml:4:", "identification.plans.p.set_point_deg",
       "only a closed-loop plan has a set point"},
      {plan_yaml("      closed_loop: true\n      set_point_deg: 58\n      kind: prbs\n      amplitude_v: 1\n "
                 "     bit_ms: 100\n      duration_s: 10\n"),
       "/tmp/ident.yaml:5:", "identification.plans.p.set_point_deg", "must be within"},
      {plan_yaml("      levels_v: [0, 1, 2, 3, 4, 5, 6]\n      level_s: 100\n"),
       "/tmp/ident.yaml:4:", "identification.plans.p", "lasts 700 s, more than 600 s"},
      {plan_yaml("      kind: prbs\n      bit_ms: 100\n      duration_s: 10\n"),
       "/tmp/ident.yaml:4:", "identification.plans.p", "amplitude_v"},
      {plan_yaml("      kind: prbs\n      amplitude_v: 1\n      bit_ms: 3\n      duration_s: 10\n"),
       "/tmp/ident.yaml:6:", "identification.plans.p.bit_ms", "whole numbers of base periods"},
      {plan_yaml("      kind: prbs\n      amplitude_v: 1\n      bit_ms: 100\n      order: 17\n      "
                 "duration_s: 10\n"),
       "/tmp/ident.yaml:7:", "identification.plans.p.order", ""},
      {plan_yaml("      kind: chirp\n      amplitude_v: 1\n      f1_hz: 300\n      duration_s: 10\n"),
       "/tmp/ident.yaml:6:", "identification.plans.p.f1_hz", "must be within"},
      {plan_yaml("      kind: sweep\n"), "/tmp/ident.yaml:4:", "identification.plans.p.kind",
       "must be one of steps, prbs, chirp"},
      {plan_yaml("      levls_v: [1]\n"), "/tmp/ident.yaml:4:", "identification.plans.p.levls_v",
       "unknown key"},
      {"identification:\n  plans:\n    Big:\n      level_s: 1\n",
       "/tmp/ident.yaml:4:", "identification.plans.Big", "a plan name is 1 to 32 characters"},
      {"identification:\n  plan: long\n", "/tmp/ident.yaml:2:", "identification.plan",
       "must be one of paper"},
  };
  for (const auto& c : cases) {
    INFO(c.yaml);
    const std::string error = error_for(c.yaml);
    INFO(error);
    CHECK(error.rfind(c.where, 0) == 0);
    CHECK_THAT(error, Catch::Contains(c.key + ":") || Catch::Contains(c.key + "."));
    CHECK_THAT(error, Catch::Contains(c.message));
  }
  // A lower voltage limit leaves the paper's plan out (its 7.5 V could not be played): a request for it says
  // so.
  // (A 7-V limit needs an exact model for the safety filter's envelope to exist: docs/safety.md.)
  const auto low = config::load_system_config_string(
      "loop:\n  voltage_limit: 7\nsafety:\n  inertia_error: 0\n  voltage_shortfall: 0\n  "
      "absolute_model_error: 0\n",
      "/tmp/ident.yaml");
  CHECK(low.section<ctl::IdentifySettings>("identify").plans.plans.empty());
  // A good file: steps with durations, a closed-loop PRBS, a chirp, and the default named.
  const auto good = config::load_system_config_string(
      "identification:\n  plan: prbs\n  plans:\n    short:\n      levels_v: [0, 3, 0]\n      durations_s: "
      "[1, 0.5, 2]\n"
      "    prbs:\n      kind: prbs\n      closed_loop: true\n      set_point_deg: 20\n      settle_s: 2\n"
      "      amplitude_v: 1.5\n      bit_ms: 100\n      order: 7\n      duration_s: 30\n"
      "    sweep:\n      kind: chirp\n      amplitude_v: 2\n      f0_hz: 0.05\n      f1_hz: 2\n      "
      "duration_s: 40\n",
      "/tmp/ident.yaml");
  REQUIRE(good.section<ctl::IdentifySettings>("identify").plans.plans.size() ==
          4);  // paper first, then the file's in file order
  CHECK(good.section<ctl::IdentifySettings>("identify").plans.plans[0].name == "paper");
  CHECK(good.section<ctl::IdentifySettings>("identify").plans.default_plan == "prbs");
  const auto& prbs = good.section<ctl::IdentifySettings>("identify")
                         .plans.plans[*good.section<ctl::IdentifySettings>("identify").plans.find("prbs")];
  CHECK(prbs.closed_loop);
  CHECK(prbs.set_point_rad == Approx(20 * kDeg));
  CHECK(prbs.bit_s == Approx(0.1));
}

TEST_CASE("identification: a plan's voltage at each tick is its level, bit or sine, and 0 outside it",
          "[identification][plan]") {
  constexpr double T = 0.002;
  SECTION("steps of different durations") {
    ctl::ExcitationSpec s;
    s.levels_v = {0.0, 3.0, -1.5};
    s.durations_s = {1.0, 0.5, 2.0};
    s.settle_s = 0.2;
    const ctl::ExcitationPlan plan(s, T);
    CHECK(plan.settle_ticks() == 100);
    CHECK(plan.ticks() == 100 + 500 + 250 + 1000);
    for (std::uint64_t k = 0; k < plan.ticks() + 10; ++k) {
      double want = 0.0;
      if (k >= 100 && k < 600) want = 0.0;
      if (k >= 600 && k < 850) want = 3.0;
      if (k >= 850 && k < 1850) want = -1.5;
      REQUIRE(plan.voltage(k) == want);
    }
  }
  SECTION("a maximal-length PRBS: period 2^n - 1, 2^(n-1) ones, for every order 2..16") {
    for (int n = 2; n <= 16; ++n) {
      INFO("order " << n);
      const std::size_t period = (std::size_t{1} << n) - 1;
      const auto seq = ctl::prbs_sequence(n, 2 * period);
      std::size_t ones = 0;
      for (std::size_t i = 0; i < period; ++i) {
        ones += seq[i] > 0.0 ? 1 : 0;
        REQUIRE(seq[i] == seq[i + period]);
      }
      CHECK(ones == period / 2 + 1);  // a maximal-length sequence has one more 1 than 0
      // No shorter period: the sequence differs from itself shifted by any proper divisor of the period.
      for (std::size_t d = 1; d < period; ++d) {
        if (period % d != 0) continue;
        bool same = true;
        for (std::size_t i = 0; i + d < period && same; ++i) same = seq[i] == seq[i + d];
        REQUIRE_FALSE(same);
      }
    }
    ctl::ExcitationSpec s;
    s.kind = ctl::ExcitationKind::prbs;
    s.amplitude_v = 2.0;
    s.bit_s = 0.1;
    s.order = 5;
    s.duration_s = 10.0;
    const ctl::ExcitationPlan plan(s, T);
    const auto bits = ctl::prbs_sequence(5, 100);
    for (std::uint64_t k = 0; k < plan.ticks(); ++k) REQUIRE(plan.voltage(k) == 2.0 * bits[k / 50]);
    CHECK(plan.voltage(plan.ticks()) == 0.0);
  }
  SECTION("a chirp from f0 to f1") {
    ctl::ExcitationSpec s;
    s.kind = ctl::ExcitationKind::chirp;
    s.amplitude_v = 1.5;
    s.f0_hz = 0.1;
    s.f1_hz = 2.0;
    s.duration_s = 20.0;
    const ctl::ExcitationPlan plan(s, T);
    REQUIRE(plan.ticks() == 10000);
    int crossings = 0;
    for (std::uint64_t k = 0; k < plan.ticks(); ++k) {
      const double t = static_cast<double>(k) * T;
      const double want = 1.5 * std::sin(2 * std::numbers::pi * (0.1 * t + 1.9 * t * t / 40.0));
      REQUIRE(plan.voltage(k) == Approx(want).margin(1e-12));
      if (k > 0 && (plan.voltage(k - 1) < 0.0) != (plan.voltage(k) < 0.0)) ++crossings;
    }
    // (f0 + f1)/2 · duration = 21 cycles: 42 sign changes.
    CHECK(std::abs(crossings - 42) <= 1);
  }
}

TEST_CASE("identify plays its plan through the loop: every voltage is the plan's, then 0 V",
          "[identification][controller]") {
  const auto c = config::load_system_config_string(
      "identification:\n  plans:\n    short:\n      levels_v: [0, 2, 4, 0, -2, -4, 0]\n      level_s: 2\n",
      "/tmp/ident.yaml");
  const auto run = eval::run_identification_virtual(c, "short", 1.0);
  REQUIRE_FALSE(run.run.faulted);
  const ctl::ExcitationPlan plan(run.plan, c.loop.base_period_s);
  REQUIRE(run.last_tick == plan.ticks() - 1);
  REQUIRE(run.run.samples.size() == plan.ticks() + 500);
  std::uint64_t limited = 0;
  double peak = 0.0;
  for (const auto& s : run.run.samples) {
    const double want = s.tick <= run.last_tick ? plan.voltage(s.tick) : 0.0;
    limited += s.safety_limited ? 1 : 0;
    peak = std::max(peak, std::abs(s.pitch_rad));
    REQUIRE(s.voltage == want);
  }
  CHECK(limited == 0);      // ±4 V swings stay far inside the envelope
  CHECK(peak > 20 * kDeg);  // and the beam did move: 4 V holds ≈ 19.5°, the step overshoots
  CHECK(run.run.samples.back().state == rt::LoopState::disarmed);
}

TEST_CASE("identify: the safety filter stays under the plan and holds the beam off the stops",
          "[identification][controller][safety]") {
  // 20 V open loop would throw the beam far past the ±58° envelope (sin θ = 0.0682·20/0.8185 > 1).
  const auto c = config::load_system_config_string(
      "identification:\n  plans:\n    hard:\n      levels_v: [0, 20, 0]\n      level_s: 6\n",
      "/tmp/ident.yaml");
  const auto run = eval::run_identification_virtual(c, "hard");
  REQUIRE_FALSE(run.run.faulted);
  std::uint64_t limited = 0;
  double peak = 0.0;
  for (const auto& s : run.run.samples) {
    limited += s.safety_limited ? 1 : 0;
    peak = std::max(peak, s.pitch_rad);
  }
  INFO("filter acted in " << limited << " ticks, peak " << peak / kDeg << " deg");
  CHECK(limited > 100);
  CHECK(peak < c.loop.safety.envelope_max_rad + 2 * kDeg);
  CHECK(peak < c.loop.pitch_limit_rad);
}

TEST_CASE("identify, closed loop: LQI holds the set point while the PRBS reaches the plant",
          "[identification][controller]") {
  const auto c = config::load_system_config_string(
      "identification:\n  plans:\n    prbs:\n      kind: prbs\n      closed_loop: true\n      set_point_deg: "
      "20\n"
      "      settle_s: 10\n      amplitude_v: 2\n      bit_ms: 100\n      order: 8\n      duration_s: 30\n",
      "/tmp/ident.yaml");
  const auto run = eval::run_identification_virtual(c, "prbs");
  REQUIRE_FALSE(run.run.faulted);
  const ctl::ExcitationPlan plan(run.plan, c.loop.base_period_s);
  // After the settle: the pitch stays near 20°, and the voltage carries the ±2 V bits.
  double sum = 0.0, worst = 0.0;
  double v_sum = 0.0, v_sq = 0.0;
  std::size_t n = 0;
  for (const auto& s : run.run.samples) {
    if (s.tick < plan.settle_ticks() || s.tick > run.last_tick) continue;
    sum += s.pitch_rad;
    worst = std::max(worst, std::abs(s.pitch_rad - 20 * kDeg));
    v_sum += s.voltage;
    v_sq += s.voltage * s.voltage;
    ++n;
  }
  const double mean_deg = sum / static_cast<double>(n) / kDeg;
  const double v_std = std::sqrt(v_sq / static_cast<double>(n) - std::pow(v_sum / static_cast<double>(n), 2));
  INFO("mean pitch " << mean_deg << " deg, worst deviation " << worst / kDeg << " deg, voltage std "
                     << v_std);
  CHECK(std::abs(mean_deg - 20.0) < 1.0);
  CHECK(worst < 10 * kDeg);
  CHECK(v_std > 1.0);  // the excitation is there: ±2 V bits
  // The settle: LQI alone brought the beam to the set point first.
  const auto& at_start = run.run.samples[plan.settle_ticks()];
  CHECK(std::abs(at_start.pitch_rad - 20 * kDeg) < 2 * kDeg);
}

// ---------------------------------------------------------------------------------------------------------
// aero2d

namespace {

const char* kShortPlans =
    "identification:\n  plans:\n    short:\n      levels_v: [0, 2, -2, 0]\n      level_s: 0.5\n";

nlohmann::json wait_identify_done(test::ControlClient& c, double timeout_s) {
  const auto start = test::Clock::now();
  nlohmann::json st;
  while (test::seconds_since(start) < timeout_s) {
    st = c.request(R"({"cmd":"status"})");
    if (st.contains("identify") && !st["identify"].value("active", true)) return st;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return st;
}

}  // namespace

TEST_CASE(
    "aero2d identify on the simulated plant: the recording and its sidecar, then 0 V and the controller of "
    "before",
    "[identification][daemon]") {
  test::TempDir dir;
  test::TelemetryReceiver rx;
  test::DaemonYaml y;
  y.extra = kShortPlans;
  test::DaemonProcess d(dir, {test::daemon_yaml(dir, rx.port(), y), {}, false, {}});
  const auto socket = dir.path() / "ctl.sock";
  REQUIRE(d.wait_ready(socket));
  test::ControlClient c(socket);

  const auto unknown = c.request(R"({"cmd":"identify","plan":"nope"})");
  CHECK(unknown["ok"] == false);
  CHECK_THAT(unknown.value("error", ""), Catch::Contains("unknown plan 'nope' (plans: paper, short"));
  CHECK(c.request(R"({"cmd":"identify","plan":7})").value("error", "") ==
        R"(identify: "plan" must be a string (a name of identification.plans))");
  CHECK_THAT(c.request(R"({"cmd":"select","controller":"identify"})").value("error", ""),
             Catch::Contains("start it with"));

  const auto reply = c.request(R"({"cmd":"identify","plan":"short"})");
  INFO(reply.dump());
  REQUIRE(reply["ok"] == true);
  CHECK(reply["duration_s"] == Approx(2.0));
  const std::filesystem::path recording = reply["recording"].get<std::string>();
  CHECK(recording.parent_path() == dir.path());
  CHECK(recording.filename().string().rfind("identify-", 0) == 0);
  // While it runs: progress in status, no select, no other recording.
  const auto during = c.request(R"({"cmd":"status"})");
  INFO(during.dump());
  CHECK(during["identify"]["active"] == true);
  CHECK(during["identify"]["plan"] == "short");
  CHECK(during["identify"]["remaining_s"].get<double>() <= 2.0);
  CHECK_THAT(c.request(R"({"cmd":"select","controller":"mpc"})").value("error", ""),
             Catch::Contains("the identification experiment runs"));
  CHECK_THAT(c.request(R"({"cmd":"record","file":"x.csv"})").value("error", ""),
             Catch::Contains("record refused"));
  CHECK_THAT(c.request(R"({"cmd":"identify"})").value("error", ""),
             Catch::Contains("an experiment is running"));

  const auto after = wait_identify_done(c, 20.0);
  INFO(after.dump());
  const auto& last = after["identify"]["last"];
  REQUIRE(last["ended"] == "completed");
  CHECK(after["state"] == "disarmed");
  CHECK(after["controller"] == "lqi");
  CHECK(after["voltage"] == 0.0);
  CHECK(after["record"]["active"] == false);

  const auto side = read_json(recording.string() + ".ident.json");
  INFO(side.dump(2));
  REQUIRE(side.is_object());
  CHECK(side["format"] == "aero2-identification");
  CHECK(side["version"] == 1);
  CHECK(side["recording"] == recording.filename().string());
  CHECK(side["config_file"] == (dir.path() / "aero2d.yaml").string());
  CHECK(side["config_hash"] == "fnv1a64:" + config::config_file_hash(dir.path() / "aero2d.yaml"));
  CHECK(side["backend"] == "sim");
  CHECK(side["base_period_s"] == 0.002);
  CHECK(side["voltage_limit"] == 24.0);
  CHECK(side["encoder_counts_per_rev"] == 2048);
  CHECK(side["excitation"]["kind"] == "steps");
  CHECK(side["excitation"]["levels_v"] == nlohmann::json{0.0, 2.0, -2.0, 0.0});
  CHECK(side["excitation"]["durations_s"] == nlohmann::json{0.5, 0.5, 0.5, 0.5});
  CHECK(side["closed_loop"] == false);
  CHECK(side["ended"] == "completed");
  CHECK(side["fault"] == "");
  CHECK(side["safety_interventions"] == 0);
  const auto first = side["first_tick"].get<std::uint64_t>();
  const auto last_tick = side["last_tick"].get<std::uint64_t>();
  CHECK(last_tick - first + 1 == 1000);

  // The recording: the plan's ticks as the plan says (by tick: a period the runner skipped is plan time
  // too), then 0 V disarmed; every row consecutive.
  const Csv csv = read_csv(recording);
  REQUIRE(csv.rows.size() > 1000);
  ctl::ExcitationSpec spec;
  spec.levels_v = {0, 2, -2, 0};
  spec.durations_s = {0.5, 0.5, 0.5, 0.5};
  const ctl::ExcitationPlan plan(spec, 0.002);
  std::size_t in_plan = 0, after_plan = 0;
  for (std::size_t i = 0; i < csv.rows.size(); ++i) {
    if (i > 0) REQUIRE(std::stoull(csv.at(i, "seq")) == std::stoull(csv.at(i - 1, "seq")) + 1);
    const auto tick = std::stoull(csv.at(i, "tick"));
    if (tick < first) continue;
    if (tick <= last_tick) {
      ++in_plan;
      REQUIRE(csv.at(i, "controller") == "identify");
      REQUIRE(csv.at(i, "state") == "armed");
      REQUIRE(csv.number(i, "voltage_v") == plan.voltage(tick - first));
    } else {
      REQUIRE(csv.number(i, "voltage_v") == 0.0);
      ++after_plan;
    }
  }
  const double skipped = after.at("loop").at("skipped_periods").get<double>();
  CHECK(static_cast<double>(in_plan) + skipped >= 1000.0);
  CHECK(after_plan > 0);
  CHECK(csv.at(csv.rows.size() - 1, "state") == "disarmed");
  CHECK(last["sidecar"] == recording.string() + ".ident.json");
  // aero2ctl status says how the last experiment ended, and where its sidecar is.
  const auto text = test::run_aero2ctl(socket, "status");
  CHECK(text.code == 0);
  CHECK_THAT(text.out, Catch::Contains("last: short completed, " + recording.string() + ".ident.json"));

  // On the simulated plant a disarmed loop is armed by identify; `disarm` ends it: "stopped".
  REQUIRE(c.request(R"({"cmd":"identify","plan":"short"})")["ok"] == true);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  REQUIRE(c.request(R"({"cmd":"disarm"})")["ok"] == true);
  const auto stopped = wait_identify_done(c, 20.0);
  INFO(stopped.dump());
  CHECK(stopped["identify"]["last"]["ended"] == "stopped");
  const auto side2 = read_json(stopped["identify"]["last"]["sidecar"].get<std::string>());
  CHECK(side2["ended"] == "stopped");
  CHECK(side2["last_tick"].get<std::uint64_t>() - side2["first_tick"].get<std::uint64_t>() < 999);
  REQUIRE(c.request(R"({"cmd":"stop"})")["ok"] == true);
  CHECK(d.wait_exit(20.0) == 0);
}

TEST_CASE(
    "aero2d identify: `stop` during the experiment commands 0 V at the next tick and the sidecar says "
    "stopped",
    "[identification][daemon][invariant]") {
  test::TempDir dir;
  test::TelemetryReceiver rx;
  test::DaemonYaml y;
  y.extra = kShortPlans;
  test::DaemonProcess d(dir, {test::daemon_yaml(dir, rx.port(), y), {}, false, {}});
  const auto socket = dir.path() / "ctl.sock";
  REQUIRE(d.wait_ready(socket));
  test::ControlClient c(socket);
  const auto reply = c.request(R"({"cmd":"identify"})");  // the paper's plan: 104 s
  REQUIRE(reply["ok"] == true);
  CHECK(reply["plan"] == "paper");
  const std::filesystem::path recording = reply["recording"].get<std::string>();
  // Into the 1.5-V level (8 s in is the first step): wait until the plan has played 9 s.
  const auto start = test::Clock::now();
  nlohmann::json st;
  while (test::seconds_since(start) < 30.0) {
    st = c.request(R"({"cmd":"status"})");
    if (st["identify"].value("elapsed_s", 0.0) >= 9.0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  REQUIRE(st["identify"]["elapsed_s"].get<double>() >= 9.0);
  REQUIRE(st["voltage"] == 1.5);
  const auto stop = c.request(R"({"cmd":"stop"})");
  REQUIRE(stop["ok"] == true);
  REQUIRE(d.wait_exit(20.0) == 0);
  const auto fin = d.final_status();
  INFO(fin.dump());
  const auto received = fin.at("exit").at("stop_received_tick").get<std::uint64_t>();
  CHECK(fin.at("exit").at("last_loop_command_v") == 0.0);
  CHECK(fin.at("identify").at("last").at("ended") == "stopped");
  const Csv csv = read_csv(recording);
  REQUIRE(!csv.rows.empty());
  // The tick after the one the stop was received at commands 0 V, and it is the recording's last.
  const auto last_row = csv.rows.size() - 1;
  const auto last_tick = std::stoull(csv.at(last_row, "tick"));
  CHECK(last_tick <= received + 2);
  CHECK(csv.number(last_row, "voltage_v") == 0.0);
  CHECK(csv.at(last_row, "final") == "1");
  for (std::size_t i = 0; i < csv.rows.size(); ++i) {
    if (std::stoull(csv.at(i, "tick")) > received + 1) REQUIRE(csv.number(i, "voltage_v") == 0.0);
  }
  const auto side = read_json(recording.string() + ".ident.json");
  INFO(side.dump(2));
  CHECK(side["ended"] == "stopped");
  CHECK(side["last_tick"].get<std::uint64_t>() <= received + 1);
  CHECK(side["last_tick"].get<std::uint64_t>() - side["first_tick"].get<std::uint64_t>() >= 4500);
}

TEST_CASE("aero2d identify on the aero2 backend: refused while disarmed, runs once a person armed",
          "[identification][daemon][aero2]") {
  test::TempDir dir;
  const std::string yaml =
      hil_test::bench_yaml("aero2") +
      "telemetry: {enabled: false}\ncontrol_socket: {path: " + (dir.path() / "ctl.sock").string() +
      "}\nrecord: {directory: " + dir.path().string() +
      "}\ndaemon: {state_directory: " + dir.path().string() + "}\n" + kShortPlans;
  // The commissioning report `arm` needs, keyed by the hash of the file DaemonProcess writes (aero2d.yaml,
  // the same text): these tests are about the experiment, not about commissioning.
  { std::ofstream(dir.path() / "aero2d.yaml") << yaml; }
  (void)daemon::write_commissioning_report(dir.path(), dir.path() / "aero2d.yaml", "aero2", "0", {}, true,
                                           0.0, 0.0);
  test::DaemonProcess d(dir, {yaml, {}, false, {}});
  const auto socket = dir.path() / "ctl.sock";
  REQUIRE(d.wait_ready(socket));
  test::ControlClient c(socket);
  const auto refused = c.request(R"({"cmd":"identify","plan":"short"})");
  INFO(refused.dump());
  CHECK(refused["ok"] == false);
  CHECK_THAT(
      refused.value("error", ""),
      Catch::Contains("identify refused: the aero2 backend is disarmed; a person at the bench arms it"));
  // Nothing was recorded and nothing moved.
  for (const auto& f : std::filesystem::directory_iterator(dir.path()))
    CHECK(f.path().filename().string().rfind("identify-", 0) != 0);
  const auto st = c.request(R"({"cmd":"status"})");
  CHECK(st["amplifiers"] == false);
  CHECK(st["identify"]["active"] == false);
  INFO(d.stderr_text());
  // A person arms: then the experiment runs.
  const auto arm = c.request(R"({"cmd":"arm"})");
  INFO(arm.dump());
  REQUIRE(arm["ok"] == true);
  const auto reply = c.request(R"({"cmd":"identify","plan":"short"})");
  INFO(reply.dump());
  REQUIRE(reply["ok"] == true);
  const auto after = wait_identify_done(c, 30.0);
  INFO(after.dump());
  CHECK(after["identify"]["last"]["ended"] == "completed");
  CHECK(after["state"] == "disarmed");
  const auto side = read_json(after["identify"]["last"]["sidecar"].get<std::string>());
  CHECK(side["backend"] == "aero2");
  CHECK(side["encoder_counts_per_rev"] == 2880);
  REQUIRE(c.request(R"({"cmd":"stop"})")["ok"] == true);
  CHECK(d.wait_exit(20.0) == 0);
}
