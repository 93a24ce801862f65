// The identification experiment's excitation (docs/daemon.md "The identification experiment"): what voltage
// the `identify` controller adds at each tick, as the configuration's `identification:` section names it.
//
//   steps  the paper's experiment (Schäfer et al., § System Model): voltage levels held for set durations,
//          applied open loop;
//   prbs   a maximal-length pseudo-random binary sequence of ±amplitude, one bit per bit_ms;
//   chirp  amplitude·sin(2π(f0·t + (f1 − f0)·t²/(2·duration))), a linear sweep from f0 to f1.
//
// closed_loop: the excitation is added to LQI's output while LQI holds set_point_deg (for benches on which
// open-loop steps reach the stops); the plan then starts with settle_s of LQI alone.
//
// ExcitationSpec is the plan as parsed (not real-time safe: strings, vectors). ExcitationPlan is its
// tick → voltage map, built once at configure time; voltage() is O(1) — a table lookup for piecewise-constant
// plans, one sin() for a chirp — without allocation, locking or system calls, so the loop thread calls it.
// The fit's tests build the same ExcitationPlan from the same configuration, so they run exactly the
// experiment aero2d runs.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/config/config_node.hpp"
#include "aero2/controllers/loop_facts.hpp"

namespace aero2::ctl {

enum class ExcitationKind : std::uint8_t { steps, prbs, chirp };

const char* to_string(ExcitationKind kind) noexcept;

// One plan, as `identification.plans.NAME` states it. Times in seconds, angles in radians, voltages in V.
struct ExcitationSpec {
  std::string name = "paper";
  ExcitationKind kind = ExcitationKind::steps;
  bool closed_loop = false;    // true: added to LQI's output around set_point_rad
  double set_point_rad = 0.0;  // closed loop: LQI's reference during the whole plan
  double settle_s = 0.0;       // LQI alone at the set point (closed loop) or 0 V (open loop) first
  // steps: levels_v[i] is held for durations_s[i]
  std::vector<double> levels_v;
  std::vector<double> durations_s;
  // prbs and chirp
  double amplitude_v = 0.0;
  double duration_s = 0.0;  // the excitation's length (after settle_s)
  // prbs: one bit per bit_s from a linear-feedback shift register of `order` bits (period 2^order − 1 bits)
  double bit_s = 0.0;
  int order = 0;
  // chirp
  double f0_hz = 0.0;
  double f1_hz = 0.0;
};

// The default plan, "paper": 0, 1.5, 3, 4.5, 6, 7.5 V, back to 0, then the same levels negative, back to 0,
// 8 s each (104 s): the paper's levels, both signs. Each level lasts about one period of the beam's swing
// (2π/√0.8185 ≈ 6.9 s at the paper's model), so every level shows frequency and damping, and each return
// to 0 V from ±7.5 V is a free swing from about ±39°.
ExcitationSpec paper_plan();

// `identification:`: every plan by name ("paper" always among them, replaced when the file defines its
// own) and the one `aero2ctl identify` plays without --plan.
struct IdentificationParams {
  std::vector<ExcitationSpec> plans;
  std::string default_plan = "paper";

  // The plan's index in `plans`, or nullopt.
  std::optional<std::size_t> find(std::string_view name) const;
};

// Parses `identification:`. Every plan is checked here (levels within ±voltage_limit, durations whole
// numbers of base periods, set points inside the soft limit, at most kMaxPlanSeconds) so that a bad plan
// stops the process with file:line:column: key: message before anything is powered.
IdentificationParams parse_identification(const config::ConfigNode& node, const LoopFacts& facts);

class ExcitationPlan {
 public:
  static constexpr double kMaxPlanSeconds = 600.0;
  static constexpr std::size_t kMaxTableEntries = std::size_t{1} << 20;

  // Not real-time safe (allocates the table). Throws std::invalid_argument for a plan that cannot be
  // played at this base period (parse_identification reports the same with the file's line).
  ExcitationPlan(ExcitationSpec spec, double base_period_s);

  // The voltage at `tick` base ticks after the plan started (tick 0: the first update): 0 during settle_s
  // and from ticks() on. O(1), no allocation: real-time safe.
  double voltage(std::uint64_t tick) const noexcept;
  // The whole plan in base ticks, settle included.
  std::uint64_t ticks() const noexcept { return settle_ticks_ + excitation_ticks_; }
  std::uint64_t settle_ticks() const noexcept { return settle_ticks_; }
  double duration_s() const noexcept { return static_cast<double>(ticks()) * period_s_; }
  double base_period_s() const noexcept { return period_s_; }
  const ExcitationSpec& spec() const noexcept { return spec_; }

 private:
  ExcitationSpec spec_;
  double period_s_;
  std::uint64_t settle_ticks_ = 0;
  std::uint64_t excitation_ticks_ = 0;
  // Piecewise-constant plans (steps, prbs): table_[i] holds ticks [i·quantum, (i+1)·quantum) after settle.
  std::uint64_t quantum_ticks_ = 1;
  std::vector<double> table_;
};

// The maximal-length sequence of an `order`-bit linear-feedback shift register (order 2..16), `bits` long
// (repeated past its period 2^order − 1), as ±1. Not real-time safe. Throws std::invalid_argument.
std::vector<double> prbs_sequence(int order, std::size_t bits);

}  // namespace aero2::ctl
