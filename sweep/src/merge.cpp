#include "aero2/sweep/merge.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "aero2/base/json_depth.hpp"
#include "aero2/sweep/figures.hpp"

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
  out << text;
  if (!out.flush()) throw std::runtime_error(path.string() + ": write failed");
}

std::string fixed(double v, int decimals) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string rise(double v) {
  return v < 0.0 ? "n/a" : fixed(v, 3);
}

// One line of text in a CSV field: quoted when it holds a comma, a quote or a line break.
std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += (c == '\n' || c == '\r') ? ' ' : c;
  }
  return out + "\"";
}

std::string md_cell(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '|') out += '\\';
    out += (c == '\n' || c == '\r') ? ' ' : c;
  }
  return out;
}

double number_at(const nlohmann::json& j, const char* key, const fs::path& file) {
  if (!j.contains(key) || !j[key].is_number())
    throw std::runtime_error(file.string() + ": '" + key + "' is missing or not a number");
  return j[key].get<double>();
}

void fill_row(Row& row, const fs::path& summary) {
  const std::string text = read_text(summary);
  if (base::json_nesting_depth(text) > 16) throw std::runtime_error(summary.string() + ": nested too deep");
  const auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.contains("controllers") || !j["controllers"].is_object() ||
      !j["controllers"].contains(row.controller) || !j["controllers"][row.controller].is_object())
    throw std::runtime_error(summary.string() + ": no results for " + row.controller);
  const auto& c = j["controllers"][row.controller];
  if (!c.contains("profile") || !c["profile"].is_object() || !c.contains("steps") || !c["steps"].is_array())
    throw std::runtime_error(summary.string() + ": malformed results for " + row.controller);
  row.profile_error_deg = number_at(c["profile"], "mean_abs_error_deg", summary);
  row.worst_steady_error_deg = 0.0;
  for (const auto& s : c["steps"]) {
    if (!s.is_object()) throw std::runtime_error(summary.string() + ": a step is not an object");
    row.worst_steady_error_deg =
        std::max(row.worst_steady_error_deg, std::abs(number_at(s, "steady_state_error_deg", summary)));
  }
  row.mean_steady_error_deg = number_at(c, "mean_abs_steady_state_error_deg", summary);
  row.mean_overshoot_pct = number_at(c, "mean_overshoot_pct", summary);
  row.mean_rise_time_s = number_at(c, "mean_rise_time_s", summary);
  row.fallbacks = static_cast<std::uint64_t>(number_at(c, "fallbacks", summary));
  const bool faulted = c.contains("faulted") && c["faulted"].is_boolean() && c["faulted"].get<bool>();
  row.status = faulted ? "FAULTED" : "ok";
  if (faulted && c.contains("fault") && c["fault"].is_string()) row.fault = c["fault"].get<std::string>();
}

nlohmann::json read_json(const fs::path& file) {
  const std::string text = read_text(file);
  if (base::json_nesting_depth(text) > 16) throw std::runtime_error(file.string() + ": nested too deep");
  auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw std::runtime_error(file.string() + ": not a JSON object");
  return j;
}

// The training's outcome (status.json) and, when it ended, its final numbers (train.json). Returns false when
// the training failed (row marked FAILED with the trainer's error).
bool fill_training(Row& row, const fs::path& task) {
  const auto status = read_json(task / "status.json");
  if (!status.contains("training") || !status["training"].is_object())
    throw std::runtime_error((task / "status.json").string() + ": no training outcome");
  const auto& t = status["training"];
  if (t.contains("error")) {
    row.status = "FAILED";
    row.fault = t["error"].is_string() ? t["error"].get<std::string>() : "the training failed";
    return false;
  }
  const fs::path file = task / "train.json";
  const auto j = read_json(file);
  row.train_steps = static_cast<std::uint64_t>(number_at(j, "steps", file));
  // null (NaN on the way out) before the first episode ended
  row.train_final_reward =
      j.contains("final_mean_episode_reward") && j["final_mean_episode_reward"].is_number()
          ? j["final_mean_episode_reward"].get<double>()
          : std::nan("");
  row.train_final_abs_error_deg = number_at(j, "final_mean_abs_error_deg", file);
  return true;
}

// mean |θ − r| of each of the plan's profiles from the task's <controller>/profiles/profiles.json.
void fill_profiles(Row& row, const Plan& plan, const fs::path& file) {
  const std::string text = read_text(file);
  if (base::json_nesting_depth(text) > 16) throw std::runtime_error(file.string() + ": nested too deep");
  const auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.contains("profiles") || !j["profiles"].is_array())
    throw std::runtime_error(file.string() + ": malformed profiles");
  for (const auto& entry : plan.profiles) {
    const std::string name = profile_entry_name(entry);
    double v = std::numeric_limits<double>::quiet_NaN();
    for (const auto& p : j["profiles"]) {
      if (!p.is_object() || !p.contains("name") || p["name"] != name) continue;
      if (!p.contains("controllers") || !p["controllers"].contains(row.controller))
        throw std::runtime_error(file.string() + ": no results for " + row.controller + " on " + name);
      const auto& c = p["controllers"][row.controller];
      const bool faulted = c.contains("faulted") && c["faulted"].is_boolean() && c["faulted"].get<bool>();
      v = faulted ? v : number_at(c, "mean_abs_error_deg", file);
    }
    row.profile_errors_deg.push_back(v);
  }
}

}  // namespace

MergeResult collect(const fs::path& dir, const Plan& plan) {
  MergeResult result;
  for (const auto& t : plan.tasks) {
    std::error_code ec;
    const bool finished = fs::is_regular_file(task_dir(dir, t.index) / "status.json", ec);
    for (const auto& c : plan.controllers) {
      Row row;
      row.task = t.index;
      row.values = t.values;
      row.controller = c;
      if (!finished) {
        row.status = "missing";
        ++result.missing;
      } else if (plan.train && !fill_training(row, task_dir(dir, t.index))) {
        ++result.failed;
      } else {
        fill_row(row, task_dir(dir, t.index) / c / "summary.json");
        if (!plan.profiles.empty())
          fill_profiles(row, plan, task_dir(dir, t.index) / c / "profiles" / "profiles.json");
        if (row.status == "FAULTED") ++result.faulted;
      }
      result.rows.push_back(row);
    }
  }
  return result;
}

std::string table_csv(const Plan& plan, const std::vector<Row>& rows) {
  std::string out = "task";
  for (const auto& k : plan.keys) out += "," + csv_field(k);
  out +=
      ",controller,status,profile80_mean_abs_error_deg,worst_abs_steady_state_error_deg,"
      "mean_abs_steady_state_error_deg,mean_overshoot_pct,mean_rise_time_s,fallbacks,";
  if (plan.train) out += "train_steps,train_final_episode_reward,train_final_abs_error_deg,";
  for (const auto& p : plan.profiles) out += csv_field(profile_entry_name(p) + "_mean_abs_error_deg") + ",";
  out += "fault\n";
  const std::string no_numbers =
      std::string(plan.train ? ",,,,,,,,," : ",,,,,,") + std::string(plan.profiles.size(), ',');
  for (const auto& r : rows) {
    out += std::to_string(r.task);
    for (const auto& v : r.values) {
      out += ',';
      out += csv_field(v);
    }
    out += "," + r.controller + "," + r.status;
    if (r.status == "missing" || r.status == "FAILED") {
      out += no_numbers + "," + csv_field(r.fault) + "\n";
      continue;
    }
    out += "," + fixed(r.profile_error_deg, 4) + "," + fixed(r.worst_steady_error_deg, 4) + "," +
           fixed(r.mean_steady_error_deg, 4) + "," + fixed(r.mean_overshoot_pct, 3) + "," +
           rise(r.mean_rise_time_s) + "," + std::to_string(r.fallbacks) + ",";
    if (plan.train) {
      out += std::to_string(r.train_steps) + "," + fixed(r.train_final_reward, 3) + ",";
      out += fixed(r.train_final_abs_error_deg, 4) + ",";
    }
    for (const double e : r.profile_errors_deg) out += (std::isfinite(e) ? fixed(e, 4) : "") + ",";
    out += csv_field(r.fault) + "\n";
  }
  return out;
}

std::string table_markdown(const Plan& plan, const std::vector<Row>& rows) {
  std::string out = "| task |";
  for (const auto& k : plan.keys) out += " " + md_cell(k) + " |";
  out +=
      " controller | 80-s mean \\|θ − r\\| [°] | worst \\|e∞\\| [°] | mean \\|e∞\\| [°] | mean Mp [%] | "
      "mean t_r [s] | fallbacks |";
  if (plan.train) out += " steps trained | final ep. reward | final training \\|θ − r\\| [°] |";
  for (const auto& p : plan.profiles) {
    out += ' ';
    out += md_cell(profile_entry_name(p));
    out += " \\|θ − r\\| [°] |";
  }
  out += "\n|---|";
  for (std::size_t i = 0; i < plan.keys.size(); ++i) out += "---|";
  out += "---|---|---|---|---|---|---|";
  if (plan.train) out += "---|---|---|";
  for (std::size_t i = 0; i < plan.profiles.size(); ++i) out += "---|";
  out += "\n";
  std::string dashes = plan.train ? " – | – | – | – | – | – | – | – | – |" : " – | – | – | – | – | – |";
  for (std::size_t i = 0; i < plan.profiles.size(); ++i) dashes += " – |";
  dashes += "\n";
  std::vector<const Row*> faulted;
  for (const auto& r : rows) {
    out += "| " + std::to_string(r.task) + " |";
    for (const auto& v : r.values) {
      out += ' ';
      out += md_cell(v);
      out += " |";
    }
    out += " " + r.controller;
    if (r.status == "missing") {
      out += " (not run) |" + dashes;
      continue;
    }
    if (r.status == "FAILED") {
      out += " (**TRAINING FAILED**) |" + dashes;
      faulted.push_back(&r);
      continue;
    }
    if (r.status == "FAULTED") {
      out += " (**FAULTED**)";
      faulted.push_back(&r);
    }
    out += " | " + fixed(r.profile_error_deg, 3) + " | " + fixed(r.worst_steady_error_deg, 3) + " | " +
           fixed(r.mean_steady_error_deg, 3) + " | " + fixed(r.mean_overshoot_pct, 2) + " | " +
           rise(r.mean_rise_time_s) + " | " + std::to_string(r.fallbacks) + " |";
    if (plan.train) {
      out += " " + std::to_string(r.train_steps) + " | " + fixed(r.train_final_reward, 2) + " | ";
      out += fixed(r.train_final_abs_error_deg, 3) + " |";
    }
    for (const double e : r.profile_errors_deg) {
      out += ' ';  // appended piecewise: GCC 12 warns (-Wrestrict) on " " + std::string&&
      out += std::isfinite(e) ? fixed(e, 3) : std::string("–");
      out += " |";
    }
    out += "\n";
  }
  for (const Row* r : faulted)
    out += "\n**task " + std::to_string(r->task) + ", " + r->controller +
           (r->status == "FAILED" ? " training failed**: " : " faulted**: ") + md_cell(r->fault) + "\n";
  return out;
}

MergeResult write_merge(const fs::path& dir) {
  const Plan plan = read_plan(dir);
  MergeResult result = collect(dir, plan);
  write_text(dir / "merged.csv", table_csv(plan, result.rows));
  write_text(dir / "merged.md", table_markdown(plan, result.rows));
  std::string why;
  const auto figures = write_sweep_figures(plan, result.rows, dir, why);
  if (figures.empty()) spdlog::info("no figures: {}", why);
  return result;
}

}  // namespace aero2::sweep
