#include "aero2/eval/robustness.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

#include "aero2/eval/report.hpp"

namespace aero2::eval {

namespace {

// The numbers of one controller on one plant, as every output format shows them.
struct RowNumbers {
  double profile_deg = 0.0;
  double x_nominal = 0.0;  // × the nominal plant's limit
  double x_plant = 0.0;    // × this plant's limit
  double max_abs_e_inf_deg = 0.0;
  double mean_mp_pct = 0.0;
  double mean_tr_s = 0.0;
  double tr_x_bound = 0.0;
  double max_u_std = 0.0;
  std::string result;  // "ok" or "fault (cause)"
};

RowNumbers numbers(const ControllerEvaluation& ev, const ResultBounds& nominal, const ResultBounds& plant) {
  RowNumbers n;
  n.profile_deg = ev.profile_mean_abs_error_deg;
  n.x_nominal = limit_ratio(n.profile_deg, nominal.valid ? nominal.profile_mean_abs_error_deg : 0.0);
  n.x_plant = limit_ratio(n.profile_deg, plant.valid ? plant.profile_mean_abs_error_deg : 0.0);
  double tr = 0.0;
  bool tr_finite = true;
  for (const auto& m : ev.step_metrics) {
    n.max_abs_e_inf_deg = std::max(n.max_abs_e_inf_deg, std::abs(m.steady_state_error));
    n.mean_mp_pct += std::abs(m.overshoot_pct);
    tr += m.rise_time_s;
    tr_finite = tr_finite && std::isfinite(m.rise_time_s);
    n.max_u_std = std::max(n.max_u_std, m.steady_voltage_std);
  }
  const double k = ev.step_metrics.empty() ? 1.0 : static_cast<double>(ev.step_metrics.size());
  n.mean_mp_pct /= k;
  n.mean_tr_s = tr_finite ? tr / k : std::nan("");
  n.tr_x_bound = limit_ratio(n.mean_tr_s, plant.valid ? plant.mean_step_rise_time_s : 0.0);
  n.result = ev.faulted ? "fault (" + ev.fault + ")" : "ok";
  return n;
}

std::string fixed(double v, int decimals, const char* suffix = "") {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f%s", decimals, v, suffix);
  return buf;
}

// A CSV field: quoted, inner quotes doubled (fault causes may hold commas).
std::string csv_field(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

}  // namespace

void drop_samples(std::vector<ControllerEvaluation>& results) {
  for (auto& ev : results) {
    ev.profile.result.samples = {};
    for (auto& s : ev.steps) s.result.samples = {};
  }
}

std::string robustness_markdown(const RobustnessReport& report) {
  std::ostringstream t;
  t << "| plant | controller | 80-s mean \\|Δ\\| | × nominal limit | × this plant's limit | max \\|e∞\\| | "
       "mean Mp | mean t_r (× bound) | max steady u std | result |\n"
    << "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& v : report.variants) {
    for (const auto& ev : v.controllers) {
      const RowNumbers n = numbers(ev, report.nominal, v.bounds);
      t << "| " << v.variant.name << " (" << v.variant.description << ") | " << ev.controller << " | "
        << fixed(n.profile_deg, 2, "°") << " | " << fixed(n.x_nominal, 2, "×") << " | "
        << fixed(n.x_plant, 2, "×") << " | " << fixed(n.max_abs_e_inf_deg, 2, "°") << " | "
        << fixed(n.mean_mp_pct, 2, " %") << " | " << fixed(n.mean_tr_s, 2, " s") << " ("
        << fixed(n.tr_x_bound, 2, "×") << ") | " << fixed(n.max_u_std, 2, " V") << " | "
        << (ev.faulted ? "**" + n.result + "**" : n.result) << " |\n";
    }
  }
  t << "\nlimit: the time-optimal tracking floor (docs/limit.md); nominal "
    << (report.nominal.valid ? fixed(report.nominal.profile_mean_abs_error_deg, 3, "°") : "n/a")
    << " for the 80-s run. Per plant:";
  for (const auto& v : report.variants) {
    t << " " << v.variant.name << " "
      << (v.bounds.valid ? fixed(v.bounds.profile_mean_abs_error_deg, 3, "°")
                         : "n/a (" + v.bounds.error + ")")
      << ";";
  }
  t << "\n";
  return t.str();
}

std::string robustness_csv(const RobustnessReport& report) {
  std::ostringstream t;
  t << "plant,controller,profile_mean_abs_error_deg,x_nominal_limit,x_plant_limit,max_abs_steady_state_error_"
       "deg,mean_overshoot_pct,mean_rise_time_s,rise_time_x_bound,max_steady_voltage_std,faulted,result\n";
  for (const auto& v : report.variants) {
    for (const auto& ev : v.controllers) {
      const RowNumbers n = numbers(ev, report.nominal, v.bounds);
      char buf[512];
      std::snprintf(buf, sizeof buf, "%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%d,", n.profile_deg,
                    n.x_nominal, n.x_plant, n.max_abs_e_inf_deg, n.mean_mp_pct, n.mean_tr_s, n.tr_x_bound,
                    n.max_u_std, ev.faulted ? 1 : 0);
      t << csv_field(v.variant.name) << "," << csv_field(ev.controller) << "," << buf << csv_field(n.result)
        << "\n";
    }
  }
  return t.str();
}

std::string robustness_json(const RobustnessReport& report) {
  nlohmann::json root;
  root["nominal_limit_deg"] =
      json_number(report.nominal.valid ? report.nominal.profile_mean_abs_error_deg : std::nan(""));
  nlohmann::json plants = nlohmann::json::array();
  for (const auto& v : report.variants) {
    nlohmann::json p;
    p["plant"] = v.variant.name;
    p["description"] = v.variant.description;
    p["limit_deg"] = json_number(v.bounds.valid ? v.bounds.profile_mean_abs_error_deg : std::nan(""));
    nlohmann::json cs = nlohmann::json::object();
    for (const auto& ev : v.controllers) {
      const RowNumbers n = numbers(ev, report.nominal, v.bounds);
      cs[ev.controller] = {{"profile_mean_abs_error_deg", n.profile_deg},
                           {"x_nominal_limit", json_number(n.x_nominal)},
                           {"x_plant_limit", json_number(n.x_plant)},
                           {"max_abs_steady_state_error_deg", n.max_abs_e_inf_deg},
                           {"mean_overshoot_pct", n.mean_mp_pct},
                           {"mean_rise_time_s", json_number(n.mean_tr_s)},
                           {"rise_time_x_bound", json_number(n.tr_x_bound)},
                           {"max_steady_voltage_std", n.max_u_std},
                           {"fallbacks", ev.fallbacks},
                           {"safety_interventions", ev.safety_interventions},
                           {"max_abs_pitch_deg", ev.max_abs_pitch_deg},
                           {"faulted", ev.faulted},
                           {"result", n.result}};
    }
    p["controllers"] = cs;
    plants.push_back(p);
  }
  root["plants"] = plants;
  return root.dump(2) + "\n";
}

void write_robustness(const RobustnessReport& report, const std::filesystem::path& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create output folder: " + ec.message());
  write_text(dir / "robustness.md", robustness_markdown(report));
  write_text(dir / "robustness.csv", robustness_csv(report));
  write_text(dir / "robustness.json", robustness_json(report));
}

}  // namespace aero2::eval
