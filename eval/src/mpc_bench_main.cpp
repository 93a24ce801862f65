// aero2-mpc-bench: how long the MPC's Ipopt solves take, and what the 2-ms tick costs while MPC runs.
// docs/mpc.md shows its --help. Exit codes: 0 done, 1 an error, 2 a usage or configuration error.
//
// Virtual part: the paper's protocol (the 80-s profile and the eight steps, or only the profile) on the
// simulated plant, one run after the other on this thread, with the same loop and controller code as
// aero2-eval. Every solve's wall and CPU time is recorded by the controller (MpcController::solve_wall_us /
// solve_cpu_us); the table gives p50 / p99 / max over all solves, the Ipopt statuses and the fallbacks.
//
// Real-time part (--realtime S): the first S seconds of the 80-s profile with the real clock — the loop on
// this thread (SCHED_FIFO when permitted) woken every 2 ms by clock_nanosleep, MPC in
// ExecutionMode::real_time with its solver thread — measuring the tick's own compute time (read + controller
// + write) and the solves.
#include <pthread.h>
#include <time.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>
#include <string>
#include <vector>

#include "aero2/base/log.hpp"
#include "aero2/base/rt_thread.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/controllers/mpc_controller.hpp"
#include "aero2/eval/metrics.hpp"
#include "aero2/rt/control_loop.hpp"
#include "aero2/rt/reference_profile.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/system/system_config.hpp"

namespace {

using aero2::ctl::MpcController;
using aero2::ctl::MpcFormulation;
using aero2::ctl::MpcModel;
using aero2::ctl::MpcParams;
using aero2::ctl::SolveTimeHistogram;
constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// Solve times of many controllers merged.
struct MergedTimes {
  std::array<std::uint64_t, SolveTimeHistogram::kBuckets + 1> counts{};
  std::uint64_t n = 0;
  double max = 0.0;
  double sum = 0.0;

  void add(const SolveTimeHistogram& h) {
    h.merge_into(counts);
    n += h.count();
    max = std::max(max, h.max_us());
    sum += h.mean_us() * static_cast<double>(h.count());
  }
  double percentile(double p) const {
    if (n == 0) return 0.0;
    const auto rank =
        std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::ceil(p * static_cast<double>(n))));
    std::uint64_t seen = 0;
    for (std::size_t i = 0; i < counts.size(); ++i) {
      seen += counts[i];
      if (seen >= rank)
        return i + 1 == counts.size()
                   ? max
                   : std::min(max, static_cast<double>(i + 1) * SolveTimeHistogram::kBucketUs);
    }
    return max;
  }
  nlohmann::json json() const {
    return {{"p50_us", percentile(0.5)},
            {"p99_us", percentile(0.99)},
            {"max_us", max},
            {"mean_us", n == 0 ? 0.0 : sum / static_cast<double>(n)},
            {"count", n}};
  }
};

struct Totals {
  std::uint64_t solves = 0, optimal = 0, acceptable = 0, iteration_limit = 0, deadline = 0, failed = 0,
                warm = 0, late = 0, fallbacks = 0, iterations = 0;
  int max_iterations = 0;
  int max_deadline_iterations = 0;
  void add(const aero2::ctl::MpcSolveStats& s) {
    solves += s.solves;
    optimal += s.optimal;
    acceptable += s.acceptable;
    iteration_limit += s.iteration_limit;
    deadline += s.deadline;
    failed += s.failed;
    warm += s.warm;
    late += s.late;
    fallbacks += s.fallbacks;
    iterations += s.iterations;
    max_iterations = std::max(max_iterations, s.max_iterations);
    max_deadline_iterations = std::max(max_deadline_iterations, s.max_deadline_iterations);
  }
  nlohmann::json json() const {
    return {{"solves", solves},
            {"optimal", optimal},
            {"acceptable", acceptable},
            {"iteration_limit", iteration_limit},
            {"deadline", deadline},
            {"failed", failed},
            {"warm_starts", warm},
            {"late", late},
            {"fallbacks", fallbacks},
            {"mean_iterations",
             solves == 0 ? 0.0 : static_cast<double>(iterations) / static_cast<double>(solves)},
            {"max_iterations", max_iterations},
            {"max_iterations_of_deadline_solves", max_deadline_iterations}};
  }
};

std::vector<double> percentiles_of(std::vector<double> v) {
  const auto p = aero2::eval::percentiles(std::move(v));
  return {p.p50, p.p99, p.max};
}

struct VirtualResult {
  std::string label;
  MergedTimes wall, cpu;
  Totals totals;
  double profile_error_deg = -1.0;
  double elapsed_s = 0.0;
  int variables = 0, constraints = 0;
};

VirtualResult run_virtual_protocol(const aero2::config::SystemConfig& base, const MpcParams& params,
                                   bool profile_only) {
  VirtualResult out;
  out.label = std::string(params.prediction == MpcModel::linear ? "mpc" : "nmpc") + " " +
              (params.formulation == MpcFormulation::condensed ? "condensed" : "sparse") + " " +
              (aero2::ctl::kkt_solver_for(params) == aero2::ctl::KktSolver::dense ? "dense" : "mumps");
  std::vector<aero2::rt::ReferenceProfile> runs{aero2::rt::ReferenceProfile::paper_80s()};
  if (!profile_only) {
    for (double t : aero2::rt::paper_step_targets_deg())
      runs.push_back(aero2::rt::ReferenceProfile::step(t / kRadToDeg));
  }
  const auto start = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < runs.size(); ++i) {
    auto backend = aero2::config::make_sim_backend(base);
    auto ctrl = std::make_unique<MpcController>(params);
    out.variables = ctrl->solver().variables();
    out.constraints = ctrl->solver().constraints();
    ctrl->prepare(aero2::ctl::ExecutionMode::virtual_clock);
    aero2::ctl::Controller* slots[] = {ctrl.get()};
    aero2::rt::ControlLoop loop(base.loop, *backend, slots, 0);
    backend->configure();
    backend->activate();
    const auto result = aero2::rt::run_virtual(loop, runs[i]);
    backend->deactivate();
    if (i == 0) {
      std::vector<double> y, r;
      for (const auto& s : result.samples) {
        y.push_back(s.pitch_rad * kRadToDeg);
        r.push_back(s.reference_rad * kRadToDeg);
      }
      out.profile_error_deg = aero2::eval::mean_abs_error(y, r);
    }
    out.wall.add(ctrl->solve_wall_us());
    out.cpu.add(ctrl->solve_cpu_us());
    out.totals.add(ctrl->solve_stats());
  }
  out.elapsed_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return out;
}

nlohmann::json run_realtime(const aero2::config::SystemConfig& base, const MpcParams& params,
                            double seconds) {
  auto backend = aero2::config::make_sim_backend(base);
  auto ctrl = std::make_unique<MpcController>(params);
  // The solver thread is created before this thread raises its own priority (it sets SCHED_OTHER anyway).
  ctrl->prepare(aero2::ctl::ExecutionMode::real_time);
  aero2::ctl::Controller* slots[] = {ctrl.get()};
  aero2::rt::ControlLoop loop(base.loop, *backend, slots, 0);
  backend->configure();
  backend->activate();
  const bool fifo = aero2::base::try_set_fifo_priority(pthread_self(), 80);
  const auto profile = aero2::rt::ReferenceProfile::paper_80s();
  const double period = base.loop.base_period_s;
  const auto ticks =
      static_cast<std::uint64_t>(std::llround(std::min(seconds, profile.duration_s()) / period));
  std::vector<double> tick_all, tick_ctrl, control_us, lateness;
  tick_all.reserve(ticks + 1);
  timespec next{};
  clock_gettime(CLOCK_MONOTONIC, &next);
  const auto period_ns = static_cast<long>(std::llround(period * 1e9));
  std::uint64_t overruns = 0;
  loop.request_arm(true);
  for (std::uint64_t k = 0; k <= ticks; ++k) {
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    const auto t0 = std::chrono::steady_clock::now();
    timespec now{};
    clock_gettime(CLOCK_MONOTONIC, &now);
    lateness.push_back(static_cast<double>(now.tv_sec - next.tv_sec) * 1e6 +
                       static_cast<double>(now.tv_nsec - next.tv_nsec) * 1e-3);
    const auto state = loop.tick(k, profile.value_at(static_cast<double>(k) * period));
    const auto t1 = std::chrono::steady_clock::now();
    const double us = std::chrono::duration<double, std::micro>(t1 - t0).count();
    const auto& s = loop.last();
    tick_all.push_back(us);
    if (s.controller_ran) {
      tick_ctrl.push_back(us);
      control_us.push_back(s.control_us);
    }
    if (state == aero2::rt::LoopState::faulted) break;
    next.tv_nsec += period_ns;
    while (next.tv_nsec >= 1'000'000'000L) {
      next.tv_nsec -= 1'000'000'000L;
      ++next.tv_sec;
    }
    timespec after{};
    clock_gettime(CLOCK_MONOTONIC, &after);
    if (after.tv_sec > next.tv_sec || (after.tv_sec == next.tv_sec && after.tv_nsec > next.tv_nsec))
      ++overruns;
  }
  aero2::base::set_time_shared(pthread_self());
  backend->deactivate();
  MergedTimes wall, cpu;
  wall.add(ctrl->solve_wall_us());
  cpu.add(ctrl->solve_cpu_us());
  Totals totals;
  totals.add(ctrl->solve_stats());
  auto trio = [](std::vector<double> v) {
    const auto p = percentiles_of(std::move(v));
    return nlohmann::json{{"p50_us", p[0]}, {"p99_us", p[1]}, {"max_us", p[2]}};
  };
  return {{"seconds", static_cast<double>(ticks) * period},
          {"solver_thread_priority", params.solver_thread_priority},
          {"sched_fifo", fifo},
          {"faulted", loop.state() == aero2::rt::LoopState::faulted},
          {"tick_us_all", trio(tick_all)},
          {"tick_us_controller_ticks", trio(tick_ctrl)},
          {"controller_update_us", trio(control_us)},
          {"wakeup_lateness_us", trio(lateness)},
          {"overruns", overruns},
          {"loop_fallbacks", loop.fallback_count()},
          {"solve_wall", wall.json()},
          {"solve_cpu", cpu.json()},
          {"solver", totals.json()}};
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2-mpc-bench");
  std::string log_level;
  std::string config_path;
  std::string formulation = "config";
  std::string linear_solver = "config";
  std::string model = "config";
  std::string runs = "protocol";
  std::string json_path;
  double realtime_s = 0.0;
  int solver_priority = -1;
  CLI::App app{
      "How long the MPC's Ipopt solves take, and what the 2-ms tick costs while MPC runs (docs/mpc.md).",
      "aero2-mpc-bench"};
  aero2::cli::configure(app);
  app.footer("Exit codes: 0 done, 1 an error, 2 usage or configuration.");
  aero2::cli::add_config_option(app, config_path);
  app.add_option("--formulation", formulation, "config, condensed, sparse or both")
      ->type_name("NAME")
      ->check(CLI::IsMember({"config", "condensed", "sparse", "both"}).description(""))
      ->capture_default_str();
  app.add_option("--linear-solver", linear_solver, "Ipopt's KKT solver: config, dense, mumps or both")
      ->type_name("NAME")
      ->check(CLI::IsMember({"config", "dense", "mumps", "both"}).description(""))
      ->capture_default_str();
  app.add_option("--model", model, "Prediction model: config, linear or nonlinear")
      ->type_name("NAME")
      ->check(CLI::IsMember({"config", "linear", "nonlinear"}).description(""))
      ->capture_default_str();
  app.add_option("--runs", runs, "protocol (80-s profile and eight steps) or profile")
      ->type_name("NAME")
      ->check(CLI::IsMember({"protocol", "profile"}).description(""))
      ->capture_default_str();
  app.add_option("--realtime", realtime_s, "Also run the first S seconds of the profile on the real clock")
      ->type_name("S")
      ->check(CLI::Range(0.0, 80.0).description(""));
  app.add_option("--solver-priority", solver_priority, "SCHED_FIFO priority of the solver thread (real time)")
      ->type_name("N")
      ->check(CLI::Range(0, 99).description(""));
  app.add_option("--json", json_path, "Also write the results as JSON")->type_name("FILE");
  aero2::cli::add_log_level(app, log_level);
  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;
  aero2::log::set_level(aero2::log::pick_level(log_level, "info"));
  try {
    const auto config = aero2::config::load_system_config(config_path);
    aero2::log::set_level(aero2::log::pick_level(log_level, config.log_level));
    MpcParams params = config.section<MpcParams>("mpc");
    if (model == "linear") params.prediction = MpcModel::linear;
    if (model == "nonlinear") params.prediction = MpcModel::nonlinear;
    if (solver_priority >= 0) params.solver_thread_priority = solver_priority;
    std::vector<MpcFormulation> forms;
    if (formulation == "config") forms.push_back(params.formulation);
    if (formulation == "condensed" || formulation == "both") forms.push_back(MpcFormulation::condensed);
    if (formulation == "sparse" || formulation == "both") forms.push_back(MpcFormulation::sparse);
    nlohmann::json report;
    report["config"] = config_path;
    report["horizon"] = params.horizon;
    std::printf(
        "| formulation, KKT solver | n / m | solves | wall p50 / p99 / max [µs] | CPU p50 / p99 / max [µs] | "
        "iterations "
        "mean / max | "
        "not optimal | fallbacks | mean |Δ| 80 s | elapsed |\n|---|---|---|---|---|---|---|---|---|---|\n");
    std::vector<aero2::ctl::KktSolver> solvers;
    if (linear_solver == "config") solvers.push_back(params.kkt_solver);
    if (linear_solver == "dense" || linear_solver == "both") solvers.push_back(aero2::ctl::KktSolver::dense);
    if (linear_solver == "mumps" || linear_solver == "both") solvers.push_back(aero2::ctl::KktSolver::mumps);
    std::vector<MpcParams> cases;
    for (MpcFormulation f : forms) {
      for (const auto k : solvers) {
        MpcParams p = params;
        p.formulation = f;
        if (p.prediction == MpcModel::nonlinear) p.formulation = MpcFormulation::sparse;
        p.kkt_solver = k;
        cases.push_back(p);
      }
    }
    for (const MpcParams& p : cases) {
      const VirtualResult r = run_virtual_protocol(config, p, runs == "profile");
      const auto& t = r.totals;
      std::printf(
          "| %s | %d / %d | %llu | %.0f / %.0f / %.0f | %.0f / %.0f / %.0f | %.2f / %d | %llu | %llu | %.2f° "
          "| %.1f s |\n",
          r.label.c_str(), r.variables, r.constraints, static_cast<unsigned long long>(t.solves),
          r.wall.percentile(0.5), r.wall.percentile(0.99), r.wall.max, r.cpu.percentile(0.5),
          r.cpu.percentile(0.99), r.cpu.max,
          t.solves == 0 ? 0.0 : static_cast<double>(t.iterations) / static_cast<double>(t.solves),
          t.max_iterations, static_cast<unsigned long long>(t.solves - t.optimal),
          static_cast<unsigned long long>(t.fallbacks), r.profile_error_deg, r.elapsed_s);
      std::fflush(stdout);
      report["virtual"][r.label] = {
          {"variables", r.variables},    {"constraints", r.constraints},
          {"solve_wall", r.wall.json()}, {"solve_cpu", r.cpu.json()},
          {"solver", t.json()},          {"profile_mean_abs_error_deg", r.profile_error_deg},
          {"elapsed_s", r.elapsed_s}};
    }
    if (realtime_s > 0.0) {
      const auto rt = run_realtime(config, params, realtime_s);
      report["realtime"] = rt;
      std::printf(
          "\nreal time (%.0f s of the 80-s profile, SCHED_FIFO %s): tick p50 / p99 / max %.1f / %.1f / %.1f "
          "µs "
          "(controller ticks: %.1f / %.1f / %.1f µs), update() p99 %.1f µs; solve wall p50 / p99 / max "
          "%.0f / %.0f / %.0f µs; late %llu, fallbacks %llu, overruns %llu\n",
          rt["seconds"].get<double>(), rt["sched_fifo"].get<bool>() ? "yes" : "no (not permitted)",
          rt["tick_us_all"]["p50_us"].get<double>(), rt["tick_us_all"]["p99_us"].get<double>(),
          rt["tick_us_all"]["max_us"].get<double>(), rt["tick_us_controller_ticks"]["p50_us"].get<double>(),
          rt["tick_us_controller_ticks"]["p99_us"].get<double>(),
          rt["tick_us_controller_ticks"]["max_us"].get<double>(),
          rt["controller_update_us"]["p99_us"].get<double>(), rt["solve_wall"]["p50_us"].get<double>(),
          rt["solve_wall"]["p99_us"].get<double>(), rt["solve_wall"]["max_us"].get<double>(),
          static_cast<unsigned long long>(rt["solver"]["late"].get<std::uint64_t>()),
          static_cast<unsigned long long>(rt["solver"]["fallbacks"].get<std::uint64_t>()),
          static_cast<unsigned long long>(rt["overruns"].get<std::uint64_t>()));
    }
    if (!json_path.empty()) {
      std::ofstream out(json_path);
      out << report.dump(2) << "\n";
      if (!out) throw std::runtime_error(json_path + ": write failed");
    }
    return 0;
  } catch (const aero2::config::ConfigError& e) {
    spdlog::error("{}", e.what());
    return 2;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
}
