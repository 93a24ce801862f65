#include "aero2/controllers/excitation_plan.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <initializer_list>
#include <numbers>
#include <numeric>
#include <stdexcept>

namespace aero2::ctl {

namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

// Whole base ticks in `seconds`, or 0 when it is not a whole (positive) number of them.
std::string format_number(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", v);
  return text;
}

// The taps of a maximal-length Fibonacci LFSR for each order (polynomial exponents; Xilinx XAPP052 and the
// usual tables list the same primitive polynomials).
const std::vector<int>& lfsr_taps(int order) {
  static const std::vector<std::vector<int>> taps{{},
                                                  {},
                                                  {2, 1},
                                                  {3, 2},
                                                  {4, 3},
                                                  {5, 3},
                                                  {6, 5},
                                                  {7, 6},
                                                  {8, 6, 5, 4},
                                                  {9, 5},
                                                  {10, 7},
                                                  {11, 9},
                                                  {12, 11, 10, 4},
                                                  {13, 12, 11, 8},
                                                  {14, 13, 12, 2},
                                                  {15, 14},
                                                  {16, 15, 13, 4}};
  return taps.at(static_cast<std::size_t>(order));
}

bool plan_name_ok(const std::string& name) {
  if (name.empty() || name.size() > 32 || !(name[0] >= 'a' && name[0] <= 'z')) return false;
  return std::all_of(name.begin(), name.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
  });
}

// The keys a plan of each kind has (besides kind, closed_loop, set_point_deg, settle_s).
const std::vector<std::string>& kind_keys(ExcitationKind kind) {
  static const std::vector<std::string> steps{"levels_v", "level_s", "durations_s"};
  static const std::vector<std::string> prbs{"amplitude_v", "bit_ms", "order", "duration_s"};
  static const std::vector<std::string> chirp{"amplitude_v", "f0_hz", "f1_hz", "duration_s"};
  switch (kind) {
    case ExcitationKind::steps:
      return steps;
    case ExcitationKind::prbs:
      return prbs;
    case ExcitationKind::chirp:
      return chirp;
  }
  return steps;
}

ExcitationSpec parse_plan(const config::ConfigNode& node, const std::string& name, double period_s,
                          double voltage_limit, double pitch_limit_rad) {
  ExcitationSpec s;
  s.name = name;
  const std::string kind = node.choice("kind", "steps", {"steps", "prbs", "chirp"});
  s.kind = kind == "steps"  ? ExcitationKind::steps
           : kind == "prbs" ? ExcitationKind::prbs
                            : ExcitationKind::chirp;
  // A key of another kind is a mistake in the plan, not a key to ignore.
  for (const auto k : {ExcitationKind::steps, ExcitationKind::prbs, ExcitationKind::chirp}) {
    if (k == s.kind) continue;
    for (const auto& key : kind_keys(k)) {
      const auto& own = kind_keys(s.kind);
      if (node.has(key) && std::find(own.begin(), own.end(), key) == own.end())
        node.fail(key, "not a key of a " + kind + " plan (kind: " + kind + ")");
    }
  }
  s.closed_loop = node.boolean("closed_loop", false);
  if (!s.closed_loop && node.has("set_point_deg"))
    node.fail("set_point_deg", "only a closed-loop plan has a set point (closed_loop: true)");
  const double limit_deg = pitch_limit_rad / kDeg;
  s.set_point_rad = node.number_in("set_point_deg", 0.0, -(limit_deg - 5.0), limit_deg - 5.0) * kDeg;
  s.settle_s = node.number_in("settle_s", 0.0, 0.0, 60.0);
  if (s.settle_s > 0.0 && whole_ticks(s.settle_s, period_s) == 0)
    node.fail("settle_s", "must be a whole number of base periods (loop.base_period_ms)");
  const auto check_duration = [&](const char* key, double seconds) {
    if (!(seconds > 0.0) || whole_ticks(seconds, period_s) == 0) {
      node.fail(key, "durations must be > 0 and whole numbers of base periods (" +
                         format_number(period_s * 1e3) + " ms, loop.base_period_ms)");
    }
  };
  double total = s.settle_s;
  if (s.kind == ExcitationKind::steps) {
    s.levels_v = node.numbers("levels_v", paper_plan().levels_v, 0);
    if (s.levels_v.size() > 256) node.fail("levels_v", "at most 256 levels");
    for (const double v : s.levels_v) {
      if (std::abs(v) > voltage_limit)
        node.fail("levels_v",
                  "every level must be within ±loop.voltage_limit (" + format_number(voltage_limit) + " V)");
    }
    // A plan that never leaves 0 V excites nothing: the fit would refuse its recording (not excited).
    if (std::all_of(s.levels_v.begin(), s.levels_v.end(), [](double v) { return v == 0.0; }))
      node.fail("levels_v", "not excited: every level is 0 V (nothing to identify)");
    if (node.has("level_s") && node.has("durations_s"))
      node.fail("durations_s", "give level_s (one duration for every level) or durations_s, not both");
    if (node.has("durations_s")) {
      s.durations_s = node.numbers("durations_s", 0);
      if (s.durations_s.size() != s.levels_v.size()) {
        node.fail("durations_s", "needs one duration per level (" + std::to_string(s.levels_v.size()) +
                                     " levels, " + std::to_string(s.durations_s.size()) + " durations)");
      }
      for (const double d : s.durations_s) check_duration("durations_s", d);
    } else {
      const double level = node.number("level_s", paper_plan().durations_s.front());
      check_duration("level_s", level);
      s.durations_s.assign(s.levels_v.size(), level);
    }
    for (const double d : s.durations_s) total += d;
  } else {
    s.amplitude_v = node.number("amplitude_v");
    if (!(s.amplitude_v > 0.0 && s.amplitude_v <= voltage_limit))
      node.fail("amplitude_v",
                "must be > 0 and ≤ loop.voltage_limit (" + format_number(voltage_limit) + " V)");
    s.duration_s = node.number("duration_s");
    check_duration("duration_s", s.duration_s);
    total += s.duration_s;
    if (s.kind == ExcitationKind::prbs) {
      s.bit_s = node.number("bit_ms") * 1e-3;
      check_duration("bit_ms", s.bit_s);
      s.order = static_cast<int>(node.integer_in("order", 9, 2, 16));
    } else {
      const double nyquist = 0.5 / period_s;
      s.f0_hz = node.number_in("f0_hz", 0.0, 0.0, nyquist);
      s.f1_hz = node.number_in("f1_hz", 0.0, 0.0, nyquist);
      if (!(s.f1_hz > 0.0 || s.f0_hz > 0.0)) node.fail("f1_hz", "a chirp needs a frequency above 0 Hz");
    }
  }
  if (total > ExcitationPlan::kMaxPlanSeconds) {
    node.fail_here("the plan lasts " + format_number(total) + " s, more than " +
                   format_number(ExcitationPlan::kMaxPlanSeconds) + " s");
  }
  try {
    (void)ExcitationPlan(s, period_s);
  } catch (const std::invalid_argument& e) {
    node.fail_here(e.what());
  }
  return s;
}

}  // namespace

const char* to_string(ExcitationKind kind) noexcept {
  switch (kind) {
    case ExcitationKind::steps:
      return "steps";
    case ExcitationKind::prbs:
      return "prbs";
    case ExcitationKind::chirp:
      return "chirp";
  }
  return "unknown";
}

ExcitationSpec paper_plan() {
  ExcitationSpec s;
  s.name = "paper";
  s.kind = ExcitationKind::steps;
  s.levels_v = {0.0, 1.5, 3.0, 4.5, 6.0, 7.5, 0.0, -1.5, -3.0, -4.5, -6.0, -7.5, 0.0};
  s.durations_s.assign(s.levels_v.size(), 8.0);
  return s;
}

std::optional<std::size_t> IdentificationParams::find(std::string_view name) const {
  for (std::size_t i = 0; i < plans.size(); ++i) {
    if (plans[i].name == name) return i;
  }
  return std::nullopt;
}

IdentificationParams parse_identification(const config::ConfigNode& node, const LoopFacts& facts) {
  const double base_period_s = facts.base_period_s;
  const double voltage_limit = facts.voltage_limit;
  const double pitch_limit_rad = facts.pitch_limit_rad;
  IdentificationParams p;
  const config::ConfigNode plans = node.child_or_empty("plans");
  for (const auto& name : plans.keys()) {
    if (!plan_name_ok(name)) {
      plans.fail(name,
                 "a plan name is 1 to 32 characters: a lower-case letter, then letters, digits, _ or -");
    }
    p.plans.push_back(parse_plan(plans.child(name), name, base_period_s, voltage_limit, pitch_limit_rad));
  }
  if (!p.find("paper")) {
    // The paper's plan at its default levels: check it against this loop (a lower voltage limit, a base
    // period that 8 s is no whole multiple of).
    ExcitationSpec paper = paper_plan();
    for (const double v : paper.levels_v) {
      if (std::abs(v) > voltage_limit) {
        paper.levels_v.clear();  // not playable here: `paper` is left out, and a request for it says so
        break;
      }
    }
    if (!paper.levels_v.empty() && whole_ticks(paper.durations_s.front(), base_period_s) != 0)
      p.plans.insert(p.plans.begin(), std::move(paper));
  }
  std::vector<std::string> names;
  for (const auto& s : p.plans) names.push_back(s.name);
  if (names.empty()) {
    // Only when neither the file nor the default gives a plan; `plan:` cannot name one then.
    if (node.has("plan")) node.fail("plan", "no plan can be played: define one under identification.plans");
    p.default_plan.clear();
    return p;
  }
  p.default_plan = node.choice("plan", p.find("paper") ? "paper" : names.front(), names);
  return p;
}

std::vector<double> prbs_sequence(int order, std::size_t bits) {
  if (order < 2 || order > 16) throw std::invalid_argument("prbs: order must be 2 to 16");
  const auto& taps = lfsr_taps(order);
  std::uint32_t state = (1U << order) - 1U;  // any non-zero start; all ones
  std::vector<double> out;
  out.reserve(bits);
  for (std::size_t i = 0; i < bits; ++i) {
    out.push_back((state & 1U) != 0U ? 1.0 : -1.0);
    std::uint32_t bit = 0;
    for (const int t : taps) bit ^= (state >> static_cast<unsigned>(order - t)) & 1U;
    state = (state >> 1U) | (bit << static_cast<unsigned>(order - 1));
  }
  return out;
}

ExcitationPlan::ExcitationPlan(ExcitationSpec spec, double base_period_s)
    : spec_(std::move(spec)), period_s_(base_period_s) {
  if (!(period_s_ > 0.0)) throw std::invalid_argument("excitation plan: the base period must be > 0");
  const auto ticks_of = [&](double seconds, const char* what) {
    const std::uint64_t n = whole_ticks(seconds, period_s_);
    if (n == 0) {
      throw std::invalid_argument(std::string("excitation plan: ") + what + " " + format_number(seconds) +
                                  " s is not a whole number of base periods");
    }
    return n;
  };
  settle_ticks_ = spec_.settle_s > 0.0 ? ticks_of(spec_.settle_s, "settle_s") : 0;
  switch (spec_.kind) {
    case ExcitationKind::steps: {
      if (spec_.levels_v.empty() || spec_.levels_v.size() != spec_.durations_s.size())
        throw std::invalid_argument("excitation plan: steps need one duration per level");
      std::vector<std::uint64_t> ticks;
      std::uint64_t quantum = 0;
      for (const double d : spec_.durations_s) {
        ticks.push_back(ticks_of(d, "a level's duration"));
        quantum = std::gcd(quantum, ticks.back());
        excitation_ticks_ += ticks.back();
      }
      if (excitation_ticks_ / quantum > kMaxTableEntries)
        throw std::invalid_argument("excitation plan: the durations have no common step of a useful size");
      quantum_ticks_ = quantum;
      table_.reserve(excitation_ticks_ / quantum);
      for (std::size_t i = 0; i < ticks.size(); ++i)
        table_.insert(table_.end(), ticks[i] / quantum, spec_.levels_v[i]);
      break;
    }
    case ExcitationKind::prbs: {
      quantum_ticks_ = ticks_of(spec_.bit_s, "bit_ms");
      excitation_ticks_ = ticks_of(spec_.duration_s, "duration_s");
      const std::uint64_t bits = (excitation_ticks_ + quantum_ticks_ - 1) / quantum_ticks_;
      if (bits > kMaxTableEntries) throw std::invalid_argument("excitation plan: too many PRBS bits");
      table_ = prbs_sequence(spec_.order, bits);
      for (auto& v : table_) v *= spec_.amplitude_v;
      break;
    }
    case ExcitationKind::chirp:
      excitation_ticks_ = ticks_of(spec_.duration_s, "duration_s");
      break;
  }
  if (static_cast<double>(ticks()) * period_s_ > kMaxPlanSeconds + 1e-9)
    throw std::invalid_argument("excitation plan: longer than " + format_number(kMaxPlanSeconds) + " s");
}

double ExcitationPlan::voltage(std::uint64_t tick) const noexcept {
  if (tick < settle_ticks_ || tick >= ticks()) return 0.0;
  const std::uint64_t k = tick - settle_ticks_;
  if (spec_.kind == ExcitationKind::chirp) {
    const double t = static_cast<double>(k) * period_s_;
    const double d = spec_.duration_s;
    const double phase = spec_.f0_hz * t + (spec_.f1_hz - spec_.f0_hz) * t * t / (2.0 * d);
    return spec_.amplitude_v * std::sin(2.0 * std::numbers::pi * phase);
  }
  return table_[static_cast<std::size_t>(k / quantum_ticks_)];
}

}  // namespace aero2::ctl
