#include "aero2/eval/evaluation.hpp"

#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <numbers>
#include <thread>

#include "aero2/config/controller_registry.hpp"

namespace aero2::eval {

namespace {
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

std::string step_name(double target_deg) {
  char buf[32];
  (void)std::snprintf(buf, sizeof buf, "step_%+.0f", target_deg);
  return buf;
}
}  // namespace

rt::VirtualRunResult run_protocol_segment(const config::SystemConfig& config, const std::string& controller,
                                          const rt::ReferenceProfile& profile) {
  auto backend = config::make_sim_backend(config);
  const auto set = config::build_controller_set(config, config::ControllerChoice::named(controller),
                                                ctl::ExecutionMode::virtual_clock);
  rt::ControlLoop loop(config.loop, *backend, set.slots, 0);
  backend->configure();
  backend->activate();
  rt::VirtualRunResult result = rt::run_virtual(loop, profile);
  backend->deactivate();
  backend->cleanup();
  return result;
}

std::vector<ControllerEvaluation> evaluate(const config::SystemConfig& config,
                                           const std::vector<std::string>& names,
                                           const EvaluationOptions& options) {
  const auto& targets = rt::paper_step_targets_deg();
  const std::size_t runs_per = 1 + targets.size();
  std::vector<ControllerEvaluation> out(names.size());
  for (std::size_t c = 0; c < names.size(); ++c) {
    out[c].controller = names[c];
    out[c].steps.resize(targets.size());
  }
  std::vector<double> wall(names.size() * runs_per, 0.0);

  // Work items: (controller, runs [first, last)). Each run builds its own plant and controller. A controller
  // whose solver is serialised process-wide (MPC: one Ipopt/MUMPS at a time, mpc_solver.cpp) gets one item
  // for all its runs, so that its compute-time figures measure solving, not waiting for another run's lock.
  struct Item {
    std::size_t controller, first, last;
  };
  std::vector<Item> items;
  for (std::size_t c = 0; c < names.size(); ++c) {
    if (config::controller_solver_serialised(names[c])) {
      items.push_back({c, 0, runs_per});
    } else {
      for (std::size_t r = 0; r < runs_per; ++r) items.push_back({c, r, r + 1});
    }
  }
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  std::mutex progress_mutex;
  std::size_t finished = 0;  // guarded by progress_mutex
  auto run_one = [&](std::size_t c, std::size_t r) {
    const auto start = std::chrono::steady_clock::now();
    if (r == 0) {
      out[c].profile.name = "profile80";
      out[c].profile.result = run_protocol_segment(config, names[c], rt::ReferenceProfile::paper_80s());
    } else {
      const double target = targets[r - 1];
      auto& rec = out[c].steps[r - 1];
      rec.name = step_name(target);
      rec.target_deg = target;
      rec.result = run_protocol_segment(config, names[c], rt::ReferenceProfile::step(target / kRadToDeg));
    }
    const double w = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    wall[c * runs_per + r] = w;
    if (options.progress) {
      const RunRecord& rec = r == 0 ? out[c].profile : out[c].steps[r - 1];
      const std::lock_guard<std::mutex> lock(progress_mutex);
      options.progress({names[c], rec.name, ++finished, names.size() * runs_per, w, rec.result.faulted});
    }
  };
  auto worker = [&]() {
    for (;;) {
      const std::size_t i = next.fetch_add(1);
      if (i >= items.size()) return;
      try {
        for (std::size_t r = items[i].first; r < items[i].last; ++r) run_one(items[i].controller, r);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next.store(items.size());
      }
    }
  };
  unsigned threads =
      options.threads != 0 ? options.threads : std::max(1U, std::thread::hardware_concurrency());
  std::vector<std::thread> pool;
  for (unsigned i = 0; i < threads; ++i) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (error) std::rethrow_exception(error);

  for (std::size_t c = 0; c < names.size(); ++c) {
    auto& ev = out[c];
    std::vector<double> compute;
    auto absorb = [&](const RunRecord& rec) {
      for (const auto& s : rec.result.samples) {
        if (s.controller_ran) compute.push_back(s.control_us);
      }
      ev.fallbacks += rec.result.fallbacks;
      if (rec.result.faulted && !ev.faulted) {
        ev.faulted = true;
        ev.fault =
            rec.name + ": " + hal::to_string(rec.result.fault.code) + ": " + rec.result.fault.message();
      }
    };
    {
      const auto& s = ev.profile.result.samples;
      std::vector<double> y(s.size()), ref(s.size());
      for (std::size_t i = 0; i < s.size(); ++i) {
        y[i] = s[i].pitch_rad * kRadToDeg;
        ref[i] = s[i].reference_rad * kRadToDeg;
      }
      ev.profile_mean_abs_error_deg = mean_abs_error(y, ref);
      absorb(ev.profile);
    }
    for (const auto& rec : ev.steps) {
      const auto& s = rec.result.samples;
      std::vector<double> t(s.size()), y(s.size()), u(s.size());
      for (std::size_t i = 0; i < s.size(); ++i) {
        t[i] = s[i].time_s;
        y[i] = s[i].pitch_rad * kRadToDeg;
        u[i] = s[i].voltage;
      }
      ev.step_metrics.push_back(step_metrics(t, y, u, rec.target_deg, 10.0));
      absorb(rec);
    }
    ev.compute_us = percentiles(std::move(compute));
    for (std::size_t r = 0; r < runs_per; ++r) ev.wall_s += wall[c * runs_per + r];
  }
  return out;
}

}  // namespace aero2::eval
