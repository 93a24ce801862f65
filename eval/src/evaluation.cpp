#include "aero2/eval/evaluation.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <exception>
#include <mutex>
#include <numbers>
#include <stdexcept>
#include <thread>

#include "aero2/controllers/reference_preview.hpp"
#include "aero2/rt/loop_lifecycle.hpp"
#include "aero2/system/controller_registry.hpp"

namespace aero2::eval {

namespace {
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

std::string step_name(double target_deg) {
  char buf[32];
  (void)std::snprintf(buf, sizeof buf, "step_%+.0f", target_deg);
  return buf;
}
}  // namespace

std::size_t protocol_run_count() {
  return 1 + rt::paper_step_targets_deg().size();
}

std::string protocol_run_name(std::size_t run) {
  return run == 0 ? "profile80" : step_name(protocol_run_target_deg(run));
}

double protocol_run_target_deg(std::size_t run) {
  if (run >= protocol_run_count()) throw std::out_of_range("protocol run " + std::to_string(run));
  return run == 0 ? 0.0 : rt::paper_step_targets_deg()[run - 1];
}

rt::ReferenceProfile protocol_run_profile(std::size_t run) {
  const double target = protocol_run_target_deg(run);
  return run == 0 ? rt::ReferenceProfile::paper_80s() : rt::ReferenceProfile::step(target / kRadToDeg);
}

rt::VirtualRunResult run_protocol_segment(const config::SystemConfig& config, const std::string& controller,
                                          const rt::ReferenceProfile& profile) {
  auto ctrl = config::make_controller(config, controller);
  return run_protocol_segment(config, *ctrl, profile);
}

rt::VirtualRunResult run_protocol_segment(const config::SystemConfig& config, ctl::Controller& controller,
                                          const rt::ReferenceProfile& profile) {
  auto backend = config::make_sim_backend(config);
  // The whole reference is known before the run: a controller that plans ahead gets it (preview.md).
  ctl::ReferencePreview preview;
  preview.step_s = config.loop.base_period_s;
  preview.reference_rad.resize(static_cast<std::size_t>(std::llround(profile.duration_s() / preview.step_s)) +
                               1);
  profile.sample(0.0, preview.step_s, preview.reference_rad);
  (void)ctl::give_preview(controller, preview);
  ctl::Controller* slots[] = {&controller};
  rt::LoopLifecycle lifecycle(config.loop, *backend, slots, 0, ctl::ExecutionMode::virtual_clock);
  lifecycle.configure();
  lifecycle.activate();
  rt::VirtualRunResult result = lifecycle.run_virtual(profile);
  lifecycle.cleanup();
  return result;
}

std::vector<ControllerEvaluation> evaluate(const config::SystemConfig& config,
                                           const std::vector<std::string>& names,
                                           const EvaluationOptions& options) {
  std::vector<ControllerSource> sources;
  for (const auto& n : names) {
    sources.push_back({n, [&config, n] { return config::make_controller(config, n); },
                       config::controller_solver_serialised(config, n), config::controller_costly(n),
                       config::controller_one_instance(n)});
  }
  return evaluate_controllers(config, sources, options);
}

std::vector<ControllerEvaluation> evaluate_controllers(const config::SystemConfig& config,
                                                       const std::vector<ControllerSource>& controllers,
                                                       const EvaluationOptions& options) {
  std::vector<std::string> names;
  for (const auto& c : controllers) names.push_back(c.name);
  const auto& targets = rt::paper_step_targets_deg();
  const std::size_t runs_per = protocol_run_count();
  std::vector<ControllerEvaluation> out(names.size());
  for (std::size_t c = 0; c < names.size(); ++c) {
    out[c].controller = names[c];
    out[c].steps.resize(targets.size());
  }
  std::vector<double> wall(names.size() * runs_per, 0.0);

  // Work items: (controller, runs [first, last)). Each run builds its own plant and controller. In one
  // process, a controller whose solver is serialised process-wide (MPC on MUMPS: one at a time,
  // mpc_solver.cpp) gets one item for all its runs, so that its compute-time figures measure solving, not
  // waiting for another run's lock. Otherwise every run is an item, and the runs of costly controllers (an
  // optimisation per update, or serialised) go first so that no long run is left alone at the end. A
  // one-instance controller (the external one: its socket path is the machine's) gets one item in any
  // runner: its runs in separate processes would bind the same socket side by side (issue 25).
  struct Item {
    std::size_t controller, first, last;
  };
  std::vector<Item> items;
  for (std::size_t c = 0; c < names.size(); ++c) {
    if (controllers[c].one_instance || (controllers[c].serialised && !options.runner_isolates_runs)) {
      items.push_back({c, 0, runs_per});
    } else {
      for (std::size_t r = 0; r < runs_per; ++r) items.push_back({c, r, r + 1});
    }
  }
  std::stable_partition(items.begin(), items.end(), [&](const Item& i) {
    const auto& c = controllers[i.controller];
    return c.costly || c.serialised || c.one_instance;
  });
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  std::mutex progress_mutex;
  std::size_t finished = 0;  // guarded by progress_mutex
  auto run_one = [&](std::size_t c, std::size_t r) {
    const auto start = std::chrono::steady_clock::now();
    RunRecord& rec = r == 0 ? out[c].profile : out[c].steps[r - 1];
    rec.name = protocol_run_name(r);
    rec.target_deg = protocol_run_target_deg(r);
    // A runner (worker processes) runs configured controllers by name; a source built in this process (a
    // Python callable) runs here.
    rec.result = options.runner
                     ? options.runner(names[c], r)
                     : run_protocol_segment(config, *controllers[c].make(), protocol_run_profile(r));
    const double w = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    wall[c * runs_per + r] = w;
    if (options.progress) {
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
        if (s.safety_limited) ++ev.safety_interventions;
        if (std::isfinite(s.truth_pitch_rad))
          ev.max_abs_pitch_deg = std::max(ev.max_abs_pitch_deg, std::abs(s.truth_pitch_rad) * kRadToDeg);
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
