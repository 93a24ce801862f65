#include "aero2/eval/baseline.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

namespace aero2::eval {

namespace {

ToleranceSpec parse_spec(const nlohmann::json& j, const std::string& key) {
  if (!j.is_object())
    throw std::runtime_error("tolerance file: " + key + ": expected {\"abs\": …, \"rel\": …}");
  ToleranceSpec t;
  for (const auto& [k, v] : j.items()) {
    if ((k != "abs" && k != "rel") || !v.is_number() || !(v.get<double>() >= 0.0))
      throw std::runtime_error("tolerance file: " + key + "." + k + ": expected abs or rel, a number ≥ 0");
    (k == "abs" ? t.abs : t.rel) = v.get<double>();
  }
  return t;
}

// "steps.+20.overshoot_pct" → "steps.overshoot_pct"
std::string generic(const std::string& metric) {
  if (metric.rfind("steps.", 0) != 0) return metric;
  const auto dot = metric.find('.', 6);
  return dot == std::string::npos ? metric : "steps." + metric.substr(dot + 1);
}

std::string number(double v, int decimals = 4) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

std::string signed_number(double v) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%+.4f", v);
  return buf;
}

const nlohmann::json* find_path(const nlohmann::json& root, std::initializer_list<const char*> path) {
  const nlohmann::json* j = &root;
  for (const char* k : path) {
    if (!j->is_object() || !j->contains(k)) return nullptr;
    j = &(*j)[k];
  }
  return j;
}

double as_number(const nlohmann::json* j) {
  if (j == nullptr) return std::nan("");
  if (j->is_boolean()) return j->get<bool>() ? 1.0 : 0.0;
  if (!j->is_number()) return std::nan("");
  return j->get<double>();
}

}  // namespace

Tolerances::Tolerances(const nlohmann::json& file) {
  if (!file.is_object()) throw std::runtime_error("tolerance file: expected an object");
  for (const auto& [k, v] : file.items()) {
    if (k == "default") {
      default_ = parse_spec(v, k);
    } else if (k == "metrics") {
      if (!v.is_object()) throw std::runtime_error("tolerance file: metrics: expected an object");
      for (const auto& [m, t] : v.items()) metrics_.emplace_back(m, parse_spec(t, "metrics." + m));
    } else if (k != "comment") {
      throw std::runtime_error("tolerance file: unknown key " + k + " (default, metrics, comment)");
    }
  }
}

ToleranceSpec Tolerances::of(const std::string& metric) const {
  const std::string g = generic(metric);
  for (const auto& [name, spec] : metrics_)
    if (name == metric || name == g) return spec;
  return default_;
}

double Tolerances::allowed(const std::string& metric, double baseline) const {
  const ToleranceSpec t = of(metric);
  return t.abs + t.rel * (std::isfinite(baseline) ? std::abs(baseline) : 0.0);
}

bool BaselineComparison::regression() const {
  return std::any_of(deltas.begin(), deltas.end(), [](const MetricDelta& d) { return d.regression; });
}

BaselineComparison compare_with_baseline(const nlohmann::json& baseline, const nlohmann::json& now,
                                         const Tolerances& tolerances, const std::vector<std::string>& only) {
  const nlohmann::json* base_controllers = find_path(baseline, {"controllers"});
  const nlohmann::json* now_controllers = find_path(now, {"controllers"});
  if (base_controllers == nullptr || !base_controllers->is_object())
    throw std::runtime_error("baseline: no \"controllers\" object (not an aero2-eval summary.json)");
  if (now_controllers == nullptr || !now_controllers->is_object())
    throw std::runtime_error("run: no \"controllers\" object (not an aero2-eval summary.json)");

  BaselineComparison out;
  // One metric: larger is worse (every gated metric is an error, a time, a spread or a count). A rise time
  // of −1 (summary.json's "never reached") is worse than any rise.
  auto compare = [&](const std::string& controller, const std::string& metric, double b, double n,
                     bool magnitude, bool rise_time) {
    MetricDelta d;
    d.controller = controller;
    d.metric = metric;
    d.baseline = b;
    d.now = n;
    d.tolerance = tolerances.allowed(metric, b);
    const auto badness = [&](double v) {
      if (rise_time && v < 0.0) return std::numeric_limits<double>::infinity();
      return magnitude ? std::abs(v) : v;
    };
    const double bb = badness(b), nb = badness(n);
    if (!std::isfinite(n) && std::isfinite(b)) {
      d.regression = true;
      d.note = "missing in the run";
    } else if (std::isinf(nb) || std::isinf(bb)) {
      d.regression = std::isinf(nb) && !std::isinf(bb);
      d.improvement = std::isinf(bb) && !std::isinf(nb);
      if (d.regression) d.note = "rise never reached";
    } else {
      d.regression = nb - bb > d.tolerance;
      d.improvement = bb - nb > d.tolerance;
    }
    out.deltas.push_back(d);
  };

  for (const auto& [name, base] : base_controllers->items()) {
    if (!only.empty() && std::find(only.begin(), only.end(), name) == only.end()) continue;
    if (!now_controllers->contains(name)) {
      MetricDelta d;
      d.controller = name;
      d.metric = "(controller)";
      d.regression = true;
      d.baseline = d.now = std::nan("");
      d.note = "missing in the run";
      out.deltas.push_back(d);
      continue;
    }
    const nlohmann::json& cur = (*now_controllers)[name];
    const auto both = [&](std::initializer_list<const char*> path) {
      return std::pair{as_number(find_path(base, path)), as_number(find_path(cur, path))};
    };
    {
      const auto [b, n] = both({"faulted"});
      compare(name, "faulted", b, n, false, false);
      if (n > 0.5 && !(b > 0.5)) out.deltas.back().note = "fault";
    }
    for (const auto* m : {"profile.mean_abs_error_deg"}) {
      const auto [b, n] = both({"profile", "mean_abs_error_deg"});
      compare(name, m, b, n, false, false);
    }
    for (const char* m : {"mean_abs_steady_state_error_deg", "mean_overshoot_pct", "mean_rise_time_s"}) {
      const auto [b, n] = both({m});
      compare(name, m, b, n, false, std::string(m) == "mean_rise_time_s");
    }
    {
      const auto [b, n] = both({"fallbacks"});
      compare(name, "fallbacks", b, n, false, false);
    }
    const nlohmann::json* bs = find_path(base, {"steps"});
    const nlohmann::json* ns = find_path(cur, {"steps"});
    if (bs == nullptr || !bs->is_array()) continue;
    for (const auto& bstep : *bs) {
      const double target = as_number(find_path(bstep, {"target_deg"}));
      const nlohmann::json* nstep = nullptr;
      if (ns != nullptr && ns->is_array()) {
        for (const auto& s : *ns)
          if (as_number(find_path(s, {"target_deg"})) == target) nstep = &s;
      }
      char label[32];
      std::snprintf(label, sizeof label, "steps.%+.0f.", target);
      for (const char* m : {"steady_state_error_deg", "overshoot_pct", "rise_time_s", "steady_voltage_std"}) {
        const double b = as_number(find_path(bstep, {m}));
        const double n = nstep != nullptr ? as_number(find_path(*nstep, {m})) : std::nan("");
        const std::string metric = std::string(m);
        // e∞ is signed: its size is what is gated. Mp is signed too in principle (an undershoot is negative).
        compare(name, label + metric, b, n, metric != "rise_time_s", metric == "rise_time_s");
      }
    }
  }
  return out;
}

std::string baseline_markdown(const BaselineComparison& c, const std::string& baseline_name) {
  std::vector<const MetricDelta*> moved;
  std::size_t regressions = 0, improvements = 0;
  for (const auto& d : c.deltas) {
    if (d.regression) ++regressions;
    if (d.improvement) ++improvements;
    const bool changed = d.regression || d.improvement ||
                         (std::isfinite(d.baseline) && std::isfinite(d.now) && d.baseline != d.now);
    if (changed) moved.push_back(&d);
  }
  std::stable_sort(moved.begin(), moved.end(), [](const MetricDelta* a, const MetricDelta* b) {
    const auto rank = [](const MetricDelta* d) { return d->regression ? 0 : d->improvement ? 1 : 2; };
    return rank(a) < rank(b);
  });
  std::ostringstream t;
  if (regressions != 0) {
    t << "**Regression**: " << regressions << " of " << c.compared() << " metrics worse than "
      << baseline_name << " beyond their tolerance.\n";
  } else {
    t << "**No regression**: " << c.compared() << " metrics compared with " << baseline_name
      << ", none worse beyond its tolerance";
    if (improvements != 0) t << "; " << improvements << " better beyond it (update the baseline)";
    t << ".\n";
  }
  if (moved.empty()) {
    t << "\nNothing moved.\n";
    return t.str();
  }
  t << "\n| | controller | metric | baseline | now | Δ | tolerance |\n|---|---|---|---|---|---|---|\n";
  for (const MetricDelta* d : moved) {
    const char* mark = d->regression ? "❌ worse" : d->improvement ? "✅ better" : "within";
    t << "| " << mark << " | " << d->controller << " | " << d->metric;
    if (!d->note.empty()) t << " (" << d->note << ")";
    t << " | " << number(d->baseline) << " | " << number(d->now) << " | "
      << signed_number(d->now - d->baseline) << " | ±" << number(d->tolerance) << " |\n";
  }
  return t.str();
}

nlohmann::json read_json_file(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) throw std::runtime_error(file.string() + ": cannot open");
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(file.string() + ": not valid JSON: " + e.what());
  }
}

}  // namespace aero2::eval
