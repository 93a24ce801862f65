#include "aero2/eval/reference_table.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <numbers>
#include <string_view>
#include <thread>

#include "aero2/eval/evaluation.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/eval/preview_limit.hpp"
#include "aero2/eval/tracking_limit.hpp"
#include "aero2/system/controller_registry.hpp"

namespace aero2::eval {

namespace {

constexpr double kDeg = 180.0 / std::numbers::pi;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// The goal of issue 29: the best controller within 1.15× of the preview limit (1.3× on a perturbed plant), or
// within 0.1° of it where the limit is below 0.5°.
constexpr double kGoalRatio = 1.15;
constexpr double kGoalRatioPerturbed = 1.3;
constexpr double kGoalSmallLimitDeg = 0.5;
constexpr double kGoalMarginDeg = 0.1;
constexpr double kMinOvershootStepRad = 2.0 / kDeg;

bool meets_goal(double error_deg, double limit_deg, bool nominal) {
  if (limit_deg < kGoalSmallLimitDeg) return error_deg <= limit_deg + kGoalMarginDeg;
  return error_deg <= (nominal ? kGoalRatio : kGoalRatioPerturbed) * limit_deg;
}

// v with `digits` decimals and a unit, or "—" when it is not a number.
std::string fmt(double v, int digits, const char* unit = "") {
  if (!std::isfinite(v)) return "—";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  std::string out(buf);
  out.append(unit);
  return out;
}

// Concatenation without operator+ chains (GCC 12's -Wrestrict misfires on long ones).
std::string cat(std::initializer_list<std::string_view> parts) {
  std::string out;
  for (const auto p : parts) out.append(p);
  return out;
}

std::string fmt3(double v) {
  return fmt(v, 3);
}
std::string fmt1(double v) {
  return fmt(v, 1);
}
std::string fmt3d(double v) {
  return fmt(v, 3, "°");
}
std::string fmt2d(double v) {
  return fmt(v, 2, "°");
}
std::string fmtx(double v) {
  return fmt(v, 2, "×");
}
std::string fmtp(double v) {
  return fmt(v, 1, " %");
}

}  // namespace

std::vector<PlantVariant> reference_table_variants() {
  return {
      {"nominal", "the configured plant", 1.0, 0.0, 0.0, 0.0},
      {"inertia+25%", "J_p × 1.25", 1.25, 0.0, 0.0, 0.0},
      {"inertia-25%", "J_p × 0.75", 0.75, 0.0, 0.0, 0.0},
      {"imbalance+0.3", "imbalance +0.3 rad/s²", 1.0, 0.3, 0.0, 0.0},
      {"imbalance-0.3", "imbalance −0.3 rad/s²", 1.0, -0.3, 0.0, 0.0},
  };
}

StepQuality step_quality(const rt::ReferenceProfile& profile, const std::vector<double>& time_s,
                         const std::vector<double>& pitch_rad) {
  StepQuality q;
  if (!profile.piecewise_constant()) return {kNaN, kNaN};
  const auto changes = profile.set_point_changes();
  for (std::size_t k = 0; k < changes.size(); ++k) {
    const auto& c = changes[k];
    const double step = c.to_rad - c.from_rad;
    // Overshoot in % of a step of a few encoder counts (0.18° each) is quantisation, not overshoot: steps
    // below 2° (random_steps_seed3 has one of 0.3°) count for the steady state only.
    const bool small = std::abs(step) < kMinOvershootStepRad;
    if (step == 0.0) continue;
    const double dir = step > 0.0 ? 1.0 : -1.0;
    // A controller with preview leaves a hold before the next change (by up to half the transition, < 1 s
    // here): the hold's overshoot and its steady state are measured up to 1 s before that change.
    const double end = c.time_s + c.hold_s - (k + 1 < changes.size() ? 1.0 : 0.0);
    double peak = 0.0;
    double tail_sum = 0.0;
    std::size_t tail_n = 0;
    for (std::size_t i = 0; i < time_s.size(); ++i) {
      const double t = time_s[i];
      if (t < c.time_s || t >= end) continue;
      peak = std::max(peak, dir * (pitch_rad[i] - c.to_rad));
      if (t >= end - 1.0) {
        tail_sum += c.to_rad - pitch_rad[i];
        ++tail_n;
      }
    }
    if (!small) q.overshoot_pct = std::max(q.overshoot_pct, 100.0 * peak / std::abs(step));
    if (tail_n > 0) q.steady_error_deg = std::max(q.steady_error_deg, std::abs(tail_sum / tail_n) * kDeg);
  }
  return q;
}

std::vector<ReferenceRow> reference_table(const config::SystemConfig& config,
                                          const std::vector<std::string>& controllers,
                                          const std::vector<ReferenceCase>& references,
                                          const std::vector<PlantVariant>& variants,
                                          const ReferenceTableOptions& options) {
  std::vector<ReferenceRow> rows;
  std::vector<config::SystemConfig> configs;
  for (const auto& v : variants) configs.push_back(with_plant_variant(config, v));
  for (const auto& v : variants) {
    for (const auto& r : references) {
      ReferenceRow row;
      row.reference = r.name;
      row.variant = v.name;
      row.results.resize(controllers.size());
      rows.push_back(std::move(row));
    }
  }
  // Work items: a row's limits (controller index −1), or one controller's run on a row. Controllers whose
  // solver is serialised process-wide (MPC on MUMPS) take one lock for their runs.
  struct Item {
    std::size_t row;
    int controller;
  };
  std::vector<Item> items;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    for (std::size_t c = 0; c < controllers.size(); ++c) items.push_back({i, static_cast<int>(c)});
  }
  for (std::size_t i = 0; i < rows.size(); ++i) items.push_back({i, -1});
  std::map<std::string, std::unique_ptr<std::mutex>> serial;
  for (const auto& c : controllers) {
    if (config::controller_solver_serialised(config, c)) serial[c] = std::make_unique<std::mutex>();
  }

  std::atomic<std::size_t> next{0};
  std::mutex report_mutex;
  std::exception_ptr error;
  const auto run_item = [&](const Item& it) {
    ReferenceRow& row = rows[it.row];
    const std::size_t v = it.row / references.size();
    const ReferenceCase& ref = references[it.row % references.size()];
    const config::SystemConfig& cfg = configs[v];
    std::string line;
    if (it.controller < 0) {
      const double u = cfg.loop.voltage_limit;
      const PreviewLimit lim = preview_limit(cfg.sim.plant, u, ref.profile);
      row.preview_limit_deg = lim.replay_mean_abs_error_rad * kDeg;
      row.preview_converged = lim.converged;
      row.preview_solve_cpu_s = lim.solve_cpu_s;
      row.no_preview_limit_deg = kNaN;
      if (ref.profile.piecewise_constant()) {
        try {
          row.no_preview_limit_deg = tracking_limit(cfg.sim.plant, u, ref.profile).mean_abs_error_rad * kDeg;
        } catch (const std::invalid_argument&) {
          // A hold shorter than the transition into it: the no-preview bound of tracking_limit is not
          // defined.
        }
      }
      line = cat({row.variant, " ", row.reference, ": preview limit ", fmt3(row.preview_limit_deg), "° (",
                  fmt1(lim.solve_cpu_s), " s CPU, ", lim.status, ")"});
    } else {
      const std::string& name = controllers[static_cast<std::size_t>(it.controller)];
      std::unique_lock<std::mutex> lock;
      if (const auto s = serial.find(name); s != serial.end()) lock = std::unique_lock(*s->second);
      const rt::VirtualRunResult run = run_protocol_segment(cfg, name, ref.profile);
      ControllerOnReference& out = row.results[static_cast<std::size_t>(it.controller)];
      out.controller = name;
      std::vector<double> t, y, r, compute;
      for (const auto& s : run.samples) {
        t.push_back(s.time_s);
        y.push_back(s.pitch_rad);
        r.push_back(s.reference_rad);
        if (s.controller_ran) compute.push_back(s.control_us);
      }
      out.mean_abs_error_deg = mean_abs_error(y, r) * kDeg;
      const StepQuality q = step_quality(ref.profile, t, y);
      out.overshoot_pct = q.overshoot_pct;
      out.steady_error_deg = q.steady_error_deg;
      out.update_p99_us = percentiles(std::move(compute)).p99;
      out.faulted = run.faulted;
      if (run.faulted) out.fault = hal::to_string(run.fault.code) + std::string(": ") + run.fault.message();
      line = cat({row.variant, " ", row.reference, " ", name, ": ", fmt3(out.mean_abs_error_deg), "°",
                  run.faulted ? " (fault)" : ""});
    }
    if (options.progress) {
      const std::lock_guard lock(report_mutex);
      options.progress(line);
    }
  };
  const auto worker = [&] {
    for (;;) {
      const std::size_t i = next.fetch_add(1);
      if (i >= items.size()) return;
      try {
        run_item(items[i]);
      } catch (...) {
        const std::lock_guard lock(report_mutex);
        if (!error) error = std::current_exception();
        next.store(items.size());
      }
    }
  };
  const unsigned threads =
      options.threads != 0 ? options.threads : std::max(1U, std::thread::hardware_concurrency());
  std::vector<std::thread> pool;
  for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  return rows;
}

std::string reference_table_markdown(const std::vector<ReferenceRow>& rows) {
  std::string md;
  std::string variant;
  for (const auto& row : rows) {
    if (row.variant != variant) {
      variant = row.variant;
      md += cat({"\n### Plant: ", variant, "\n\n| reference | no-preview limit | preview limit |"});
      for (const auto& c : row.results) md += cat({" ", c.controller, " |"});
      md += " best / preview limit | goal |\n|---|---|---|";
      for (std::size_t i = 0; i < row.results.size(); ++i) md += "---|";
      md += "---|---|\n";
    }
    md += cat({"| ", row.reference, " | ", fmt3d(row.no_preview_limit_deg), " | ",
               fmt3d(row.preview_limit_deg), row.preview_converged ? "" : " (not converged)", " |"});
    double best = std::numeric_limits<double>::infinity();
    const ControllerOnReference* best_c = nullptr;
    for (const auto& c : row.results) {
      if (c.faulted) {
        md += " fault |";
        continue;
      }
      md += cat(
          {" ", fmt3d(c.mean_abs_error_deg), " (", fmtx(c.mean_abs_error_deg / row.preview_limit_deg), ")"});
      if (std::isfinite(c.overshoot_pct)) {
        md += cat({" Mp ", fmtp(c.overshoot_pct), " e∞ ", fmt2d(c.steady_error_deg)});
      }
      md += " |";
      if (c.mean_abs_error_deg < best) {
        best = c.mean_abs_error_deg;
        best_c = &c;
      }
    }
    if (best_c != nullptr) {
      md += cat({" ", best_c->controller, " ", fmtx(best / row.preview_limit_deg), " | ",
                 meets_goal(best, row.preview_limit_deg, row.variant == "nominal") ? "met" : "not met",
                 " |\n"});
    } else {
      md += " — | — |\n";
    }
  }
  return md;
}

}  // namespace aero2::eval
