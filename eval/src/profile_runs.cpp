#include "aero2/eval/profile_runs.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "aero2/base/display_number.hpp"
#include "aero2/eval/plot.hpp"
#include "aero2/eval/result_bounds.hpp"
#include "aero2/eval/tracking_limit.hpp"
#include "aero2/rt/paper_profiles.hpp"
#include "aero2/system/controller_registry.hpp"
#include "aero2/system/profile_file.hpp"

namespace aero2::eval {

namespace {

constexpr double kRadToDeg = 180.0 / std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// The step metrics of each set-point change: y relative to the old set point, from the change to the next.
void measure_steps(const rt::ReferenceProfile& profile, ProfileRun& run) {
  if (!profile.piecewise_constant()) return;
  const auto& s = run.result.samples;
  double sum_e = 0.0, sum_tr = 0.0;
  for (const auto& c : profile.set_point_changes()) {
    std::vector<double> t, y, u;
    for (const auto& x : s) {
      if (x.time_s < c.time_s - 1e-9 || x.time_s >= c.time_s + c.hold_s - 1e-9) continue;
      t.push_back(x.time_s);
      y.push_back((x.pitch_rad - c.from_rad) * kRadToDeg);
      u.push_back(x.voltage);
    }
    if (t.size() < 2) break;  // the run faulted before this change
    const double settle = std::min(5.0, c.hold_s / 3.0);
    StepMetrics m = step_metrics(t, y, u, (c.to_rad - c.from_rad) * kRadToDeg, c.time_s, settle);
    run.steps.push_back(m);
    sum_e += std::abs(m.steady_state_error);
    sum_tr += m.rise_time_s;  // NaN stays NaN: a rise never reached
    run.max_overshoot_pct = std::max(run.max_overshoot_pct, m.overshoot_pct);
  }
  if (!run.steps.empty()) {
    const auto n = static_cast<double>(run.steps.size());
    run.mean_abs_steady_state_error_deg = sum_e / n;
    run.mean_rise_time_s = sum_tr / n;
  }
}

void measure(const rt::ReferenceProfile& profile, ProfileRun& run) {
  const auto& s = run.result.samples;
  std::vector<double> y(s.size()), r(s.size()), compute;
  for (std::size_t i = 0; i < s.size(); ++i) {
    y[i] = s[i].pitch_rad * kRadToDeg;
    r[i] = s[i].reference_rad * kRadToDeg;
    if (s[i].controller_ran) compute.push_back(s[i].control_us);
  }
  run.mean_abs_error_deg = mean_abs_error(y, r);
  run.compute_us = percentiles(std::move(compute));
  run.faulted = run.result.faulted;
  if (run.faulted)
    run.fault = hal::to_string(run.result.fault.code) + std::string(": ") + run.result.fault.message();
  measure_steps(profile, run);
}

std::string number(double v, int decimals) {
  if (!std::isfinite(v)) return "n/a";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, display_number(v, decimals));
  return buf;
}

Series signal(const std::string& label, const rt::VirtualRunResult& run, double (*value)(const rt::Sample&)) {
  Series out;
  out.label = label;
  for (const auto& x : run.samples) {
    out.x.push_back(x.time_s);
    out.y.push_back(value(x));
  }
  return out;
}

// As the 80-s figure: pitch against the reference, the tracking error, each controller's voltage.
Figure profile_figure(const ProfileEvaluation& p) {
  Figure fig;
  fig.title = p.profile.name() + " (simulated plant)";
  fig.x_label = "time [s]";
  Series ref = signal("reference r", p.runs.front().result,
                      [](const rt::Sample& s) { return s.reference_rad * kRadToDeg; });
  ref.dashed = true;
  ref.rgb = 0x404040;
  Panel pitch{"pitch", "pitch [deg]", {ref}};
  Panel error{"tracking error θ − r", "θ − r [deg]", {}};
  for (const auto& run : p.runs) {
    pitch.series.push_back(
        signal(run.controller, run.result, [](const rt::Sample& s) { return s.pitch_rad * kRadToDeg; }));
    error.series.push_back(signal(run.controller, run.result, [](const rt::Sample& s) {
      return (s.pitch_rad - s.reference_rad) * kRadToDeg;
    }));
  }
  fig.panels = {pitch, error};
  for (const auto& run : p.runs) {
    Panel u{run.controller + ": motor voltage",
            "u [V]",
            {signal(run.controller, run.result, [](const rt::Sample& s) { return s.voltage; })}};
    u.height = 0.7;
    fig.panels.push_back(u);
  }
  return fig;
}

}  // namespace

rt::ReferenceProfile resolve_profile(const config::SystemConfig& config, const std::string& name_or_file,
                                     std::string* source) {
  for (const auto& p : rt::paper_profiles()) {
    if (p.name() == name_or_file) {
      if (source != nullptr) *source = "built-in";
      return p;
    }
  }
  if (source != nullptr) *source = name_or_file;
  return config::load_profile_file(name_or_file, config::profile_bounds(config));
}

std::vector<ProfileEvaluation> evaluate_profiles(const config::SystemConfig& config,
                                                 const std::vector<std::string>& names,
                                                 std::vector<ProfileEvaluation> profiles,
                                                 const EvaluationOptions& options) {
  std::vector<ControllerSource> sources;
  for (const auto& n : names) {
    sources.push_back({n, [&config, n] { return config::make_controller(config, n); },
                       config::controller_solver_serialised(config, n), config::controller_costly(n),
                       config::controller_one_instance(n)});
  }
  return evaluate_profiles(config, sources, std::move(profiles), options);
}

std::vector<ProfileEvaluation> evaluate_profiles(const config::SystemConfig& config,
                                                 const std::vector<ControllerSource>& controllers,
                                                 std::vector<ProfileEvaluation> profiles,
                                                 const EvaluationOptions& options) {
  for (auto& p : profiles) {
    p.runs.assign(controllers.size(), ProfileRun{});
    for (std::size_t c = 0; c < controllers.size(); ++c) p.runs[c].controller = controllers[c].name;
    p.limit_mean_abs_error_deg = kNaN;
    if (!p.profile.piecewise_constant()) {
      p.limit_note = "continuous profile: the no-preview limit is defined for steps";
      continue;
    }
    try {
      p.limit_mean_abs_error_deg =
          tracking_limit(config.sim.plant, config.loop.voltage_limit, p.profile).mean_abs_error_rad *
          kRadToDeg;
    } catch (const std::invalid_argument& e) {
      p.limit_note = e.what();
    }
  }
  // Work items as evaluate_controllers(): a serialised or one-instance controller gets one item for all its
  // runs; the costly ones go first.
  struct Item {
    std::size_t controller, first, last;
  };
  std::vector<Item> items;
  for (std::size_t c = 0; c < controllers.size(); ++c) {
    if (controllers[c].serialised || controllers[c].one_instance) {
      items.push_back({c, 0, profiles.size()});
    } else {
      for (std::size_t r = 0; r < profiles.size(); ++r) items.push_back({c, r, r + 1});
    }
  }
  std::stable_partition(items.begin(), items.end(), [&](const Item& i) {
    const auto& c = controllers[i.controller];
    return c.costly || c.serialised || c.one_instance;
  });
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex mutex;
  std::size_t finished = 0;
  const std::size_t total = controllers.size() * profiles.size();
  auto worker = [&] {
    for (;;) {
      const std::size_t i = next.fetch_add(1);
      if (i >= items.size()) return;
      try {
        for (std::size_t r = items[i].first; r < items[i].last; ++r) {
          const auto start = std::chrono::steady_clock::now();
          ProfileRun& run = profiles[r].runs[items[i].controller];
          run.result =
              run_protocol_segment(config, *controllers[items[i].controller].make(), profiles[r].profile);
          measure(profiles[r].profile, run);
          run.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
          if (options.progress) {
            const std::lock_guard<std::mutex> lock(mutex);
            options.progress(
                {run.controller, profiles[r].profile.name(), ++finished, total, run.wall_s, run.faulted});
          }
        }
      } catch (...) {
        const std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
        next.store(items.size());
      }
    }
  };
  const unsigned threads =
      options.threads != 0 ? options.threads : std::max(1U, std::thread::hardware_concurrency());
  std::vector<std::thread> pool;
  for (unsigned t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  return profiles;
}

std::string profiles_json(const std::vector<ProfileEvaluation>& results, const config::SystemConfig& config) {
  nlohmann::json root;
  root["config"] = config.file.string();
  root["base_period_s"] = config.loop.base_period_s;
  nlohmann::json list = nlohmann::json::array();
  for (const auto& p : results) {
    nlohmann::json j;
    j["name"] = p.profile.name();
    j["source"] = p.source;
    j["duration_s"] = p.profile.duration_s();
    j["piecewise_constant"] = p.profile.piecewise_constant();
    j["limit_mean_abs_error_deg"] = json_number(p.limit_mean_abs_error_deg);
    if (!p.limit_note.empty()) j["limit_note"] = p.limit_note;
    nlohmann::json runs = nlohmann::json::object();
    for (const auto& r : p.runs) {
      nlohmann::json rj;
      rj["mean_abs_error_deg"] = r.mean_abs_error_deg;
      rj["limit_ratio"] = json_number(limit_ratio(r.mean_abs_error_deg, p.limit_mean_abs_error_deg));
      if (p.profile.piecewise_constant()) {
        nlohmann::json steps = nlohmann::json::array();
        for (const auto& m : r.steps) {
          steps.push_back({{"target_deg", m.target},
                           {"steady_state_error_deg", m.steady_state_error},
                           {"overshoot_pct", m.overshoot_pct},
                           {"rise_time_s", json_number(m.rise_time_s)}});
        }
        rj["steps"] = steps;
        rj["mean_abs_steady_state_error_deg"] = r.mean_abs_steady_state_error_deg;
        rj["max_overshoot_pct"] = r.max_overshoot_pct;
        rj["mean_rise_time_s"] = json_number(r.mean_rise_time_s);
      }
      rj["compute_time_us"] = {{"p50", r.compute_us.p50},
                               {"p99", r.compute_us.p99},
                               {"max", r.compute_us.max},
                               {"updates", r.compute_us.count}};
      rj["faulted"] = r.faulted;
      if (r.faulted) rj["fault"] = r.fault;
      rj["wall_s"] = r.wall_s;
      runs[r.controller] = rj;
    }
    j["controllers"] = runs;
    list.push_back(j);
  }
  root["profiles"] = list;
  return root.dump(2) + "\n";
}

std::string profiles_markdown(const std::vector<ProfileEvaluation>& results) {
  std::ostringstream t;
  t << "| profile | controller | mean \\|θ − r\\| | × no-preview limit | mean \\|e∞\\| | max Mp | mean t_r "
       "|\n"
    << "|---|---|---|---|---|---|---|\n";
  for (const auto& p : results) {
    const std::string limit = std::isfinite(p.limit_mean_abs_error_deg)
                                  ? " (limit " + number(p.limit_mean_abs_error_deg, 2) + "°)"
                                  : "";
    for (const auto& r : p.runs) {
      const bool steps = p.profile.piecewise_constant();
      const double ratio = limit_ratio(r.mean_abs_error_deg, p.limit_mean_abs_error_deg);
      t << "| " << p.profile.name() << limit << " | " << r.controller << " | "
        << number(r.mean_abs_error_deg, 2) << "° | " << (std::isfinite(ratio) ? number(ratio, 2) + "×" : "—")
        << " | " << (steps ? number(r.mean_abs_steady_state_error_deg, 2) + "°" : "—") << " | "
        << (steps ? number(r.max_overshoot_pct, 2) + " %" : "—") << " | "
        << (steps ? number(r.mean_rise_time_s, 2) + " s" : "—") << (r.faulted ? " | **faulted**" : "")
        << " |\n";
    }
  }
  return t.str();
}

void write_profile_report(const std::vector<ProfileEvaluation>& results, const config::SystemConfig& config,
                          const std::filesystem::path& dir, const ReportOptions& options) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw std::runtime_error(dir.string() + ": cannot create output folder: " + ec.message());
  write_text(dir / "profiles.json", profiles_json(results, config));
  write_text(dir / "profiles.md", profiles_markdown(results));
  for (const auto& p : results) {
    if (options.csv) {
      for (const auto& r : p.runs)
        write_run_csv(dir / (r.controller + "_" + p.profile.name() + ".csv"), r.result);
    }
    if (options.figures && !p.runs.empty())
      write_figure(profile_figure(p), dir / ("profile_" + p.profile.name()));
  }
}

}  // namespace aero2::eval
