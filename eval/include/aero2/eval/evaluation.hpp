// The paper's evaluation protocol run on the loop core under the virtual clock: the 80-s profile and the
// eight step tests, each from rest at 0° with a fresh plant and a fresh controller.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "aero2/eval/metrics.hpp"
#include "aero2/rt/virtual_run.hpp"
#include "aero2/system/system_config.hpp"

namespace aero2::eval {

struct RunRecord {
  std::string name;         // "profile80" or "step_+5"
  double target_deg = 0.0;  // step target (0 for the profile)
  rt::VirtualRunResult result;
};

struct ControllerEvaluation {
  std::string controller;
  RunRecord profile;
  double profile_mean_abs_error_deg = 0.0;
  std::vector<RunRecord> steps;
  std::vector<StepMetrics> step_metrics;  // in degrees, in the order of rt::paper_step_targets_deg()
  Percentiles compute_us;                 // wall time of every controller update over all runs
  std::uint64_t fallbacks = 0;
  std::uint64_t safety_interventions = 0;  // ticks the safety filter changed the voltage, all runs
  double max_abs_pitch_deg = 0.0;          // the beam's largest |true pitch| over all runs
  bool faulted = false;
  std::string fault;    // first fault's cause, if any
  double wall_s = 0.0;  // wall time of the whole protocol for this controller
};

// One finished run, reported while the evaluation works (aero2-eval prints a line per run to stderr).
struct RunProgress {
  const std::string& controller;
  const std::string& run;  // "profile80", "step_+5", ...
  std::size_t done = 0;    // runs finished so far, this one included
  std::size_t total = 0;
  double wall_s = 0.0;  // this run
  bool faulted = false;
};

// The protocol's runs of one controller, numbered: 0 the 80-s profile, 1 … 8 the step tests in the order of
// rt::paper_step_targets_deg().
std::size_t protocol_run_count();
std::string protocol_run_name(std::size_t run);   // "profile80", "step_+5", ...
double protocol_run_target_deg(std::size_t run);  // the step's target, 0 for the profile
rt::ReferenceProfile protocol_run_profile(std::size_t run);

// Runs run number `run` of `controller` (a fresh plant and controller) and returns its record.
using RunFunction = std::function<rt::VirtualRunResult(const std::string& controller, std::size_t run)>;

struct EvaluationOptions {
  unsigned threads = 0;  // 0: one per core
  // Called from the worker threads, one call at a time, after each run; empty: no reports.
  std::function<void(const RunProgress&)> progress;
  // How a run is made; empty: in this process (run_protocol_segment on `config`). Called from the worker
  // threads concurrently.
  RunFunction runner;
  // The runner puts every run in its own process (parallel_runs.hpp): a solver that is serialised
  // process-wide (MPC) then needs no single thread for all its runs.
  bool runner_isolates_runs = false;
};

// Runs the protocol for each named controller. Runs are independent and spread over threads.
std::vector<ControllerEvaluation> evaluate(const config::SystemConfig& config,
                                           const std::vector<std::string>& names,
                                           const EvaluationOptions& options = {});

// A controller to evaluate that is not (only) a configured name: each run gets a fresh one from make().
// serialised: all its runs on one thread, one after the other (a process-wide solver such as MPC's, or a
// controller that calls into the Python interpreter, python/src/python_controller.hpp).
struct ControllerSource {
  std::string name;
  std::function<std::unique_ptr<ctl::Controller>()> make;
  bool serialised = false;
  bool costly = false;  // its runs are scheduled first, so that no long run is left alone at the end
  // one_instance: all its runs on one thread, one after the other, whatever the runner: a resource of the
  // machine (the external controller's socket path) that separate processes would share too.
  bool one_instance = false;
};
std::vector<ControllerEvaluation> evaluate_controllers(const config::SystemConfig& config,
                                                       const std::vector<ControllerSource>& controllers,
                                                       const EvaluationOptions& options = {});

// One run of one controller on a fresh simulated plant (used by evaluate and by tests), set up and torn down
// by rt::LoopLifecycle: configure, activate, run_virtual, cleanup.
rt::VirtualRunResult run_protocol_segment(const config::SystemConfig& config, const std::string& controller,
                                          const rt::ReferenceProfile& profile);
rt::VirtualRunResult run_protocol_segment(const config::SystemConfig& config, ctl::Controller& controller,
                                          const rt::ReferenceProfile& profile);

}  // namespace aero2::eval
