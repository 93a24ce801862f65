#include "aero2/eval/report.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <exception>
#include <fstream>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>

#include "aero2/base/display_number.hpp"
#include "aero2/eval/plot.hpp"
#include "aero2/eval/result_bounds.hpp"

namespace aero2::eval {

namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// Steps in the order 5, 10, 20, 40, −5, −10, −20, −40 (rt::paper_step_targets_deg()).
const std::map<std::string, PaperColumn>& paper_table() {
  static const std::map<std::string, PaperColumn> table{
      {"lqi",
       {{-0.10, -0.02, 0.14, 0.10, -0.08, 0.20, -0.14, 0.08},
        {6.90, 1.76, 1.77, 2.64, 10.71, 0.00, 2.65, 1.75},
        {0.80, 0.80, 1.10, 1.10, 0.80, 0.90, 1.00, 1.10},
        2.91,
        "low"}},
      {"mpc",
       {{0.08, -0.20, -0.39, -0.43, 0.10, 0.20, 0.22, 0.08},
        {10.71, 1.73, 0.86, 4.78, 6.90, 1.73, 0.87, 6.58},
        {1.00, 1.30, 1.00, 1.40, 1.20, 1.30, 1.00, 1.40},
        3.72,
        "high",
        "the paper's weights on the identified model overshoot this much in simulation: the model's damping "
        "ratio is 0.03 (docs/results.md), and the bench damps more (friction, a thrust that is not linear in "
        "the voltage) than the model says"}},
      {"ppo",
       {{0.78, 0.68, 0.14, 0.45, -0.61, -0.51, 0.04, -0.45},
        {45.83, 30.19, 21.24, 14.67, 48.00, 29.63, 20.18, 17.33},
        {1.00, 0.50, 0.40, 0.50, 0.50, 0.40, 0.40, 0.50},
        3.16,
        "low",
        "the policy is one aero2-train trained on the simulated plant (policies/README.md), not the paper's "
        "agent; "
        "on the bench the paper's agent overshot more at small steps (docs/results.md)"}},
  };
  return table;
}

double mean_abs(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += std::abs(x);
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

// A number with a fixed number of decimals and a unit suffix; "n/a" for NaN (a rise never reached).
struct Unit {
  int decimals;
  const char* suffix;
  bool sign = false;
};
constexpr Unit kDegrees{2, "°"};
constexpr Unit kPercent{2, " %"};
constexpr Unit kSeconds{2, " s"};
constexpr Unit kTarget{0, "°", true};

std::string fmt(const Unit& unit, double v) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, unit.sign ? "%+.*f%s" : "%.*f%s", unit.decimals,
                display_number(v, unit.decimals), unit.suffix);
  return buf;
}

// Appends v in fixed notation with `decimals` digits and then `end`. std::to_chars gives the correctly
// rounded digits, exactly what printf's "%.Nf" prints (both are exact), at a fraction of its cost: the CSVs
// are 1.3 M lines per `make run`.
void append_fixed(std::string& line, double v, int decimals, char end) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed, decimals);
  line.append(buf, r.ec == std::errc() ? r.ptr : buf);
  line.push_back(end);
}

void write_csv(const std::filesystem::path& path, const rt::VirtualRunResult& run) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (f == nullptr) throw std::runtime_error(path.string() + ": cannot open for writing");
  std::string text = "t_s,reference_deg,pitch_measured_deg,pitch_true_deg,voltage_v\n";
  text.reserve(text.size() + run.samples.size() * 64);
  for (const auto& s : run.samples) {
    // Pitch to 1e-10° (≈ 2e-12 rad) so that a run can be compared with another implementation to 1e-9 rad
    // from this file alone (tests/python/test_env.py compares the Python environment with it).
    append_fixed(text, s.time_s, 3, ',');
    append_fixed(text, s.reference_rad * kRadToDeg, 4, ',');
    append_fixed(text, s.pitch_rad * kRadToDeg, 10, ',');
    append_fixed(text, s.truth_pitch_rad * kRadToDeg, 10, ',');
    append_fixed(text, s.voltage, 4, '\n');
  }
  const bool written = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  if (std::fclose(f) != 0 || !written) throw std::runtime_error(path.string() + ": write failed");
}

// One signal of a run between t_from and t_to as a plot series (plot.cpp reduces it to its envelope).
Series series_of(const std::string& label, const rt::VirtualRunResult& run, double t_from, double t_to,
                 double (*value)(const rt::Sample&)) {
  Series s;
  s.label = label;
  for (const auto& x : run.samples) {
    if (x.time_s < t_from || x.time_s > t_to) continue;
    s.x.push_back(x.time_s);
    s.y.push_back(value(x));
  }
  return s;
}

double pitch_deg(const rt::Sample& s) {
  return s.pitch_rad * kRadToDeg;
}
double reference_deg(const rt::Sample& s) {
  return s.reference_rad * kRadToDeg;
}
// θ − r on the measured pitch, the signal the 80-s mean |Δ| is taken over (evaluation.cpp).
double tracking_error_deg(const rt::Sample& s) {
  return (s.pitch_rad - s.reference_rad) * kRadToDeg;
}
double voltage(const rt::Sample& s) {
  return s.voltage;
}

Series reference_series(const rt::VirtualRunResult& run, double t_from, double t_to) {
  Series ref = series_of("reference r", run, t_from, t_to, reference_deg);
  ref.dashed = true;
  ref.rgb = 0x404040;
  return ref;
}

// The voltage panels are shorter than the pitch panels: they show what each controller asks of the motor.
constexpr double kVoltagePanelHeight = 0.7;

// profile80: pitch against the reference, the tracking error, then each controller's voltage in its own
// panel (PPO's ±24-V switching would flatten the others on a shared axis).
Figure profile_figure(const std::vector<ControllerEvaluation>& results) {
  Figure fig;
  fig.title = "80-s reference run (simulated plant)";
  fig.x_label = "time [s]";
  Panel pitch{"pitch", "pitch [deg]", {reference_series(results.front().profile.result, 0.0, 1e9)}};
  Panel error{"tracking error θ − r", "θ − r [deg]", {}};
  for (const auto& ev : results) {
    pitch.series.push_back(series_of(ev.controller, ev.profile.result, 0.0, 1e9, pitch_deg));
    error.series.push_back(series_of(ev.controller, ev.profile.result, 0.0, 1e9, tracking_error_deg));
  }
  fig.panels = {pitch, error};
  for (const auto& ev : results) {
    Panel u{ev.controller + ": motor voltage",
            "u [V]",
            {series_of(ev.controller, ev.profile.result, 0.0, 1e9, voltage)}};
    u.height = kVoltagePanelHeight;
    fig.panels.push_back(u);
  }
  return fig;
}

// steps: positive targets left, negative right; under each pitch panel the voltage of the same runs.
Figure steps_figure(const std::vector<ControllerEvaluation>& results) {
  constexpr double kFrom = 8.0, kTo = 25.0;
  Figure fig;
  fig.title = "Step responses: 10 s at 0 deg, then the target (shown from 8 s to 25 s)";
  fig.x_label = "time [s]";
  fig.columns = 2;
  fig.height_per_panel = 320;
  const auto& first = results.front().steps;
  std::vector<std::size_t> positive, negative;
  for (std::size_t k = 0; k < first.size(); ++k)
    (first[k].target_deg >= 0.0 ? positive : negative).push_back(k);
  const std::size_t rows = std::max(positive.size(), negative.size());
  auto pitch_panel = [&](std::size_t k) {
    Panel p{"target " + fmt(Unit{0, " deg", true}, first[k].target_deg),
            "pitch [deg]",
            {reference_series(first[k].result, kFrom, kTo)}};
    for (const auto& ev : results)
      p.series.push_back(series_of(ev.controller, ev.steps[k].result, kFrom, kTo, pitch_deg));
    return p;
  };
  auto voltage_panel = [&](std::size_t k) {
    Panel p{"voltage, target " + fmt(Unit{0, " deg", true}, first[k].target_deg),
            "u [V]",
            {},
            kVoltagePanelHeight};
    for (const auto& ev : results)
      p.series.push_back(series_of(ev.controller, ev.steps[k].result, kFrom, kTo, voltage));
    return p;
  };
  // Row-major grid: a row of pitch panels, then the row of their voltages. A missing side stays blank.
  for (std::size_t r = 0; r < rows; ++r) {
    for (int kind = 0; kind < 2; ++kind) {
      for (const auto* side : {&positive, &negative}) {
        if (r < side->size()) {
          fig.panels.push_back(kind == 0 ? pitch_panel((*side)[r]) : voltage_panel((*side)[r]));
        } else {
          fig.panels.emplace_back("", "", std::vector<Series>{}, kind == 0 ? 1.0 : kVoltagePanelHeight);
        }
      }
    }
  }
  return fig;
}

void write_figures(const std::vector<ControllerEvaluation>& results, const std::filesystem::path& dir) {
  if (results.empty()) return;
  write_figure(profile_figure(results), dir / "profile80");
  write_figure(steps_figure(results), dir / "steps");
}

}  // namespace

double json_number(double v) {
  return std::isfinite(v) ? v : -1.0;
}

void write_run_csv(const std::filesystem::path& path, const rt::VirtualRunResult& run) {
  write_csv(path, run);
}

void write_text(const std::filesystem::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
  out << text;
  if (!out) throw std::runtime_error(path.string() + ": write failed");
}

const PaperColumn* paper_column(const std::string& controller) {
  const auto& t = paper_table();
  auto it = t.find(controller);
  return it == t.end() ? nullptr : &it->second;
}

std::string summary_json(const std::vector<ControllerEvaluation>& results,
                         const config::SystemConfig& config) {
  return summary_json(results, config, result_bounds(config));
}

std::string summary_json(const std::vector<ControllerEvaluation>& results, const config::SystemConfig& config,
                         const ResultBounds& bounds) {
  nlohmann::json root;
  root["config"] = config.file.string();
  root["protocol"] = {{"profile", "paper 80-s run: 0,5,-5,20,-20,40,-40,0 deg, 10 s each"},
                      {"steps", "10 s at 0 deg, then 60 s at the target; y_inf = mean of the last 5 s"},
                      {"base_period_s", config.loop.base_period_s}};
  // The physical limit for this plant and voltage clamp (docs/limit.md), and each result as a multiple of it.
  if (bounds.valid) {
    root["limit"] = {{"method", "time-optimal bang-bang transitions on the nonlinear model (docs/limit.md)"},
                     {"voltage_limit", bounds.voltage_limit},
                     {"profile_mean_abs_error_deg", bounds.profile_mean_abs_error_deg},
                     {"step_rise_time_s", bounds.step_rise_time_s},
                     {"mean_rise_time_s", bounds.mean_step_rise_time_s}};
  } else {
    root["limit"] = {{"error", bounds.error}};
  }
  const auto ratio = [&](double value, double bound) { return json_number(limit_ratio(value, bound)); };
  nlohmann::json controllers = nlohmann::json::object();
  for (const auto& ev : results) {
    nlohmann::json c;
    c["profile"] = {{"mean_abs_error_deg", ev.profile_mean_abs_error_deg},
                    {"limit_ratio", ratio(ev.profile_mean_abs_error_deg, bounds.profile_mean_abs_error_deg)}};
    nlohmann::json steps = nlohmann::json::array();
    std::vector<double> e, mp, tr;
    for (std::size_t k = 0; k < ev.step_metrics.size(); ++k) {
      const auto& m = ev.step_metrics[k];
      const double bound_tr = bounds.valid ? bounds.step_rise_time_s[k] : 0.0;
      steps.push_back({{"target_deg", m.target},
                       {"steady_state_error_deg", m.steady_state_error},
                       {"overshoot_pct", m.overshoot_pct},
                       {"rise_time_s", json_number(m.rise_time_s)},
                       {"rise_time_limit_ratio", ratio(m.rise_time_s, bound_tr)},
                       {"steady_voltage_std", m.steady_voltage_std}});
      e.push_back(m.steady_state_error);
      mp.push_back(m.overshoot_pct);
      tr.push_back(m.rise_time_s);
    }
    c["steps"] = steps;
    c["mean_abs_steady_state_error_deg"] = mean_abs(e);
    c["mean_overshoot_pct"] = mean_abs(mp);
    c["mean_rise_time_s"] = json_number(mean_abs(tr));
    c["mean_rise_time_limit_ratio"] = ratio(mean_abs(tr), bounds.mean_step_rise_time_s);
    c["compute_time_us"] = {{"p50", ev.compute_us.p50},
                            {"p99", ev.compute_us.p99},
                            {"max", ev.compute_us.max},
                            {"mean", ev.compute_us.mean},
                            {"updates", ev.compute_us.count}};
    c["fallbacks"] = ev.fallbacks;
    c["safety_interventions"] = ev.safety_interventions;
    c["max_abs_pitch_deg"] = ev.max_abs_pitch_deg;
    c["faulted"] = ev.faulted;
    if (ev.faulted) c["fault"] = ev.fault;
    c["wall_s"] = ev.wall_s;
    controllers[ev.controller] = c;
  }
  root["controllers"] = controllers;
  return root.dump(2) + "\n";
}

std::string table_markdown(const std::vector<ControllerEvaluation>& results) {
  ResultBounds none;
  none.error = "not computed";
  return table_markdown(results, none);
}

std::string table_markdown(const std::vector<ControllerEvaluation>& results, const ResultBounds& bounds) {
  std::ostringstream t;
  // "× of the limit" after a value: how far it is from what the motors allow (docs/limit.md).
  const auto times_limit = [&](double value, double bound) {
    const double r = limit_ratio(value, bound);
    return std::isfinite(r) ? fmt(Unit{2, "×"}, r) : std::string("n/a");
  };
  t << "| metric | r | limit |";
  // A faulted controller's numbers come from runs that ended in the safe state: marked in its header and
  // explained under the table.
  for (const auto& ev : results)
    t << " " << ev.controller << (ev.faulted ? " (sim, FAULTED)" : " (sim)") << " | paper (bench) |";
  t << "\n|---|---|---|";
  for (std::size_t i = 0; i < results.size(); ++i) t << "---|---|";
  t << "\n";
  const auto& targets = rt::paper_step_targets_deg();
  // bound_of(k): the limit for step k (NaN: none for this metric); the mean row's bound is mean_bound.
  auto block = [&](const char* metric, const Unit& unit_fmt, auto ours, auto paper, auto bound_of) {
    for (std::size_t k = 0; k < targets.size(); ++k) {
      const double bound = bound_of(k);
      t << "| " << (k == 0 ? metric : "") << " | " << fmt(kTarget, targets[k]) << " | "
        << (std::isfinite(bound) ? fmt(unit_fmt, bound) : "–") << " |";
      for (const auto& ev : results) {
        const PaperColumn* p = paper_column(ev.controller);
        const double v = ours(ev.step_metrics[k]);
        t << " " << fmt(unit_fmt, v);
        if (std::isfinite(bound)) t << " (" << times_limit(v, bound) << ")";
        t << " | " << (p ? fmt(unit_fmt, paper(*p, k)) : "–") << " |";
      }
      t << "\n";
    }
  };
  auto mean_row = [&](const char* label, const Unit& unit_fmt, auto ours, auto paper_vec, double bound) {
    t << "| " << label << " | | " << (std::isfinite(bound) ? "**" + fmt(unit_fmt, bound) + "**" : "–")
      << " |";
    for (const auto& ev : results) {
      std::vector<double> v;
      for (const auto& m : ev.step_metrics) v.push_back(ours(m));
      const PaperColumn* p = paper_column(ev.controller);
      t << " **" << fmt(unit_fmt, mean_abs(v)) << "**";
      if (std::isfinite(bound)) t << " (" << times_limit(mean_abs(v), bound) << ")";
      t << " | " << (p ? fmt(unit_fmt, mean_abs(paper_vec(*p))) : "–") << " |";
    }
    t << "\n";
  };
  constexpr double kNone = std::numeric_limits<double>::quiet_NaN();
  const auto no_bound = [](std::size_t) { return kNone; };
  const auto rise_bound = [&](std::size_t k) { return bounds.valid ? bounds.step_rise_time_s[k] : kNone; };
  block(
      "e∞", kDegrees, [](const StepMetrics& m) { return m.steady_state_error; },
      [](const PaperColumn& p, std::size_t k) { return p.steady_state_error_deg[k]; }, no_bound);
  mean_row(
      "mean \\|e∞\\|", kDegrees, [](const StepMetrics& m) { return m.steady_state_error; },
      [](const PaperColumn& p) { return p.steady_state_error_deg; }, kNone);
  block(
      "Mp", kPercent, [](const StepMetrics& m) { return m.overshoot_pct; },
      [](const PaperColumn& p, std::size_t k) { return p.overshoot_pct[k]; }, no_bound);
  mean_row(
      "mean Mp", kPercent, [](const StepMetrics& m) { return m.overshoot_pct; },
      [](const PaperColumn& p) { return p.overshoot_pct; }, kNone);
  block(
      "t_r", kSeconds, [](const StepMetrics& m) { return m.rise_time_s; },
      [](const PaperColumn& p, std::size_t k) { return p.rise_time_s[k]; }, rise_bound);
  mean_row(
      "mean t_r", kSeconds, [](const StepMetrics& m) { return m.rise_time_s; },
      [](const PaperColumn& p) { return p.rise_time_s; },
      bounds.valid ? bounds.mean_step_rise_time_s : kNone);
  t << "| mean \\|Δ\\|, 80-s run | | "
    << (bounds.valid ? "**" + fmt(kDegrees, bounds.profile_mean_abs_error_deg) + "**" : "–") << " |";
  for (const auto& ev : results) {
    const PaperColumn* p = paper_column(ev.controller);
    t << " **" << fmt(kDegrees, ev.profile_mean_abs_error_deg) << "**";
    if (bounds.valid)
      t << " (" << times_limit(ev.profile_mean_abs_error_deg, bounds.profile_mean_abs_error_deg) << ")";
    t << " | " << (p ? fmt(kDegrees, p->mean_abs_profile_error_deg) : "–") << " |";
  }
  t << "\n| steady-state u std (max over steps) | | – |";
  for (const auto& ev : results) {
    double mx = 0.0;
    for (const auto& m : ev.step_metrics) mx = std::max(mx, m.steady_voltage_std);
    t << " " << fmt(Unit{2, " V"}, mx) << " | – |";
  }
  t << "\n| compute per update p50 / p99 / max | | – |";
  for (const auto& ev : results) {
    const PaperColumn* p = paper_column(ev.controller);
    t << " " << fmt(Unit{2, ""}, ev.compute_us.p50) << " / " << fmt(Unit{2, ""}, ev.compute_us.p99) << " / "
      << fmt(Unit{1, " µs"}, ev.compute_us.max) << " | " << (p ? p->effort : "–") << " |";
  }
  t << "\n| solver fallbacks | | – |";
  for (const auto& ev : results) t << " " << ev.fallbacks << " | – |";
  t << "\n";
  if (bounds.valid) {
    t << "\nlimit: what the motors allow at ±" << fmt(Unit{0, " V"}, bounds.voltage_limit)
      << " on this plant (time-optimal transitions, no preview; docs/limit.md); (N×) = N times the limit.\n";
  } else {
    t << "\nlimit: not available (" << bounds.error << ").\n";
  }
  for (const auto& ev : results) {
    const PaperColumn* p = paper_column(ev.controller);
    if (p == nullptr || *p->overshoot_note == '\0') continue;
    std::vector<double> mp;
    for (const auto& m : ev.step_metrics) mp.push_back(m.overshoot_pct);
    const double sim = mean_abs(mp);
    const double bench = mean_abs(p->overshoot_pct);
    if (std::isfinite(sim) && std::abs(sim - bench) > kOvershootNoteGapPct) {
      t << "\n"
        << ev.controller << ": mean Mp " << fmt(kPercent, sim) << " in simulation, " << fmt(kPercent, bench)
        << " on the paper's bench: " << p->overshoot_note << ".\n";
    }
  }
  for (const auto& ev : results)
    if (ev.faulted) t << "\n**" << ev.controller << " faulted**: " << ev.fault << "\n";
  return t.str();
}

void write_report(const std::vector<ControllerEvaluation>& results, const config::SystemConfig& config,
                  const std::filesystem::path& dir, const ReportOptions& options) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create output folder: " + ec.message());
  const ResultBounds bounds = result_bounds(config);
  write_text(dir / "summary.json", summary_json(results, config, bounds));
  write_text(dir / "table.md", table_markdown(results, bounds));
  // The CSVs (≈ 0.3 s of CPU per controller) on a second thread while this one draws the figures (PLplot
  // keeps global state, so the figures stay on one thread): the report is the serial tail of `make run`.
  std::exception_ptr csv_error;
  std::thread csv_writer;
  if (options.csv) {
    csv_writer = std::thread([&] {
      try {
        for (const auto& ev : results) {
          write_csv(dir / (ev.controller + "_" + ev.profile.name + ".csv"), ev.profile.result);
          for (const auto& s : ev.steps) write_csv(dir / (ev.controller + "_" + s.name + ".csv"), s.result);
        }
      } catch (...) {
        csv_error = std::current_exception();
      }
    });
  }
  std::exception_ptr figure_error;
  try {
    if (options.figures) write_figures(results, dir);
  } catch (...) {
    figure_error = std::current_exception();
  }
  if (csv_writer.joinable()) csv_writer.join();
  if (csv_error) std::rethrow_exception(csv_error);
  if (figure_error) std::rethrow_exception(figure_error);
}

}  // namespace aero2::eval
