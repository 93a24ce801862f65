#include "aero2/eval/two_dof_protocol.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

namespace aero2::eval {

namespace {
constexpr double kDeg = std::numbers::pi / 180.0;

// v with the given decimals, then the unit ("°", " %", " s", " V").
std::string fixed(double v, int decimals, const char* unit) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return std::string(buf) + unit;
}
}  // namespace

std::string TwoDofStep::name() const {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%+.0f", target_deg);
  return (axis == TwoDofAxis::pitch ? "pitch_" : "yaw_") + std::string(buf);
}

std::vector<TwoDofStep> two_dof_protocol_steps() {
  std::vector<TwoDofStep> steps;
  for (double t : {5.0, -5.0, 10.0, -10.0, 20.0, -20.0}) steps.push_back({TwoDofAxis::pitch, t});
  for (double t : {30.0, -30.0, 60.0, -60.0, 90.0, -90.0}) steps.push_back({TwoDofAxis::yaw, t});
  return steps;
}

TwoDofStepResult run_two_dof_lqi_step(const sim::TwoDofPlantParams& plant_params,
                                      const ctl::TwoDofLqiParams& lqi_params, const TwoDofStep& step,
                                      const TwoDofTiming& timing) {
  sim::TwoDofPlant plant(plant_params);
  plant.reset(sim::TwoDofState{});
  ctl::TwoDofLqiParams lp = lqi_params;
  lp.period_s = timing.period_s;
  ctl::TwoDofLqi lqi(lp);

  const auto ticks =
      static_cast<std::size_t>(std::llround((timing.hold_s + timing.step_s) / timing.period_s));
  std::vector<double> t(ticks), stepped(ticks), held(ticks), u_stepped(ticks), ref(ticks);
  TwoDofStepResult res;
  res.step = step;
  ctl::TwoDofMeasurement m;
  for (std::size_t k = 0; k < ticks; ++k) {
    const double now = static_cast<double>(k) * timing.period_s;
    const sim::TwoDofCounts c = plant.encoder_counts();
    m.pitch_rad = plant.pitch_counts_to_rad(c.pitch);
    m.yaw_rad = plant.yaw_counts_to_rad(c.yaw);
    const double target = now >= timing.hold_s ? step.target_deg * kDeg : 0.0;
    ctl::TwoDofReference r;
    (step.axis == TwoDofAxis::pitch ? r.pitch_rad : r.yaw_rad) = target;
    if (k == 0) lqi.reset(m);
    const ctl::TwoDofVoltages u = lqi.update(m, r);
    if (!std::isfinite(u.pitch_rotor) || !std::isfinite(u.yaw_rotor)) res.finite = false;
    const bool pitch_stepped = step.axis == TwoDofAxis::pitch;
    if (now >= timing.hold_s) {
      const double held_true = pitch_stepped ? plant.state().yaw_rad : plant.state().pitch_rad;
      res.held_excursion_true_deg = std::max(res.held_excursion_true_deg, std::abs(held_true) / kDeg);
    }
    t[k] = now;
    stepped[k] = (pitch_stepped ? m.pitch_rad : m.yaw_rad) / kDeg;
    held[k] = (pitch_stepped ? m.yaw_rad : m.pitch_rad) / kDeg;
    u_stepped[k] = pitch_stepped ? u.pitch_rotor : u.yaw_rotor;
    ref[k] = target / kDeg;
    res.max_abs_voltage = std::max({res.max_abs_voltage, std::abs(u.pitch_rotor), std::abs(u.yaw_rotor)});
    plant.advance(u.pitch_rotor, u.yaw_rotor, timing.period_s);
    m.applied_pitch_rotor_v = u.pitch_rotor;
    m.applied_yaw_rotor_v = u.yaw_rotor;
  }
  res.stepped = step_metrics(t, stepped, u_stepped, step.target_deg, timing.hold_s, timing.settle_window_s);
  res.mean_abs_error_deg = mean_abs_error(stepped, ref);
  double final_sum = 0.0;
  std::size_t final_n = 0;
  for (std::size_t k = 0; k < ticks; ++k) {
    if (t[k] >= timing.hold_s) res.held_excursion_deg = std::max(res.held_excursion_deg, std::abs(held[k]));
    if (t[k] >= t.back() - timing.settle_window_s) {
      final_sum += held[k];
      ++final_n;
    }
  }
  res.held_final_deg = final_n > 0 ? final_sum / static_cast<double>(final_n) : 0.0;
  return res;
}

TwoDofProtocolResult run_two_dof_lqi_protocol(const sim::TwoDofPlantParams& plant,
                                              const ctl::TwoDofLqiParams& lqi, const TwoDofTiming& timing) {
  TwoDofProtocolResult out;
  for (const TwoDofStep& s : two_dof_protocol_steps())
    out.steps.push_back(run_two_dof_lqi_step(plant, lqi, s, timing));
  for (TwoDofAxis axis : {TwoDofAxis::pitch, TwoDofAxis::yaw}) {
    TwoDofProtocolResult::Axis& a = axis == TwoDofAxis::pitch ? out.pitch : out.yaw;
    std::size_t n = 0;
    for (const TwoDofStepResult& r : out.steps) {
      if (r.step.axis != axis) continue;
      ++n;
      a.mean_overshoot_pct += r.stepped.overshoot_pct;
      a.mean_rise_time_s += r.stepped.rise_time_s;
      a.mean_abs_error_deg += r.mean_abs_error_deg;
      a.max_abs_steady_state_error_deg =
          std::max(a.max_abs_steady_state_error_deg, std::abs(r.stepped.steady_state_error));
      a.max_held_excursion_deg = std::max(a.max_held_excursion_deg, r.held_excursion_deg);
      a.max_held_excursion_true_deg = std::max(a.max_held_excursion_true_deg, r.held_excursion_true_deg);
    }
    if (n > 0) {
      a.mean_overshoot_pct /= static_cast<double>(n);
      a.mean_rise_time_s /= static_cast<double>(n);
      a.mean_abs_error_deg /= static_cast<double>(n);
    }
  }
  return out;
}

std::string two_dof_table_markdown(const TwoDofProtocolResult& result) {
  std::string s =
      "| run | e∞ | Mp | t_r | mean \\|error\\| | held axis: excursion (true) | held axis: final | max "
      "\\|u\\| |\n"
      "|---|---|---|---|---|---|---|---|\n";
  for (const TwoDofStepResult& r : result.steps) {
    s += "| " + r.step.name() + " | " + fixed(r.stepped.steady_state_error, 3, "°") + " | " +
         fixed(r.stepped.overshoot_pct, 2, " %") + " | " + fixed(r.stepped.rise_time_s, 2, " s") + " | " +
         fixed(r.mean_abs_error_deg, 2, "°") + " | " + fixed(r.held_excursion_deg, 2, "°") + " (" +
         fixed(r.held_excursion_true_deg, 2, "°") + ") | " + fixed(r.held_final_deg, 3, "°") + " | " +
         fixed(r.max_abs_voltage, 1, " V") + " |\n";
  }
  s += "\n| stepped axis | mean Mp | max \\|e∞\\| | mean t_r | mean \\|error\\| | max held excursion (true) "
       "|\n"
       "|---|---|---|---|---|---|\n";
  for (TwoDofAxis axis : {TwoDofAxis::pitch, TwoDofAxis::yaw}) {
    const TwoDofProtocolResult::Axis& a = axis == TwoDofAxis::pitch ? result.pitch : result.yaw;
    s += std::string("| ") + (axis == TwoDofAxis::pitch ? "pitch (yaw held)" : "yaw (pitch held)") + " | " +
         fixed(a.mean_overshoot_pct, 2, " %") + " | " + fixed(a.max_abs_steady_state_error_deg, 3, "°") +
         " | " + fixed(a.mean_rise_time_s, 2, " s") + " | " + fixed(a.mean_abs_error_deg, 2, "°") + " | " +
         fixed(a.max_held_excursion_deg, 2, "°") + " (" + fixed(a.max_held_excursion_true_deg, 2, "°") +
         ") |\n";
  }
  return s;
}

}  // namespace aero2::eval
