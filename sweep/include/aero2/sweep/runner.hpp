// Running a sweep's tasks. A task is one variant: aero2-eval is run as a subprocess (posix_spawn) once per
// controller, one after the other, each on one thread, results in DIR/tasks/task-NNNN/<controller>/. A task
// is finished once DIR/tasks/task-NNNN/status.json exists: it is written (atomically, by rename) only after
// every controller's evaluation ended with results (exit 0, or exit 1 with a faulted run in summary.json).
// A finished task is never redone; an unfinished one (killed, or an evaluation error) is started afresh.
//
// A task of a training sweep first runs aero2-train on its variant (policy.safetensors, train.json and the
// training curve in the task's folder, train.log its output), then aero2-eval on that policy
// (`--policy trained=FILE`), results in DIR/tasks/task-NNNN/trained/. A training that ends with an error
// (aero2-train exit 1) is a result too: status.json records it, and the merge marks the row FAILED.
//
// The same `task` entry point runs a task under `run --jobs N` (child processes of aero2-sweep), a Slurm
// array task and a Kubernetes Indexed Job pod, so all three give the same files.
//
// Not real-time code.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "aero2/sweep/plan.hpp"

namespace aero2::sweep {

// The task index a scheduler gives this process: SLURM_ARRAY_TASK_ID, else JOB_COMPLETION_INDEX (Kubernetes
// Indexed Job); nullopt when neither is set. std::runtime_error when the variable is not a number.
std::optional<std::size_t> index_from_environment();

bool task_finished(const std::filesystem::path& dir, std::size_t index);

// Runs task `index` of the plan in DIR with the aero2-eval at `eval_program` (and, for a training sweep, the
// aero2-train at `train_program`). Returns 0 when the task is finished (now or before), 1 when an evaluation
// ended without results or the trainer did not end (its log is named on stderr).
int run_task(const std::filesystem::path& dir, std::size_t index, const std::filesystem::path& eval_program,
             const std::filesystem::path& train_program = {});

struct LocalOptions {
  unsigned jobs = 1;                    // processes at a time
  std::filesystem::path self;           // the aero2-sweep program (children run `self task DIR --index I`)
  std::filesystem::path eval_program;   // passed on to the children
  bool progress = true;                 // a line on stderr per finished task
  std::filesystem::path train_program;  // aero2-train, passed on to the children of a training sweep
};

struct LocalSummary {
  std::size_t skipped = 0;  // finished before this run
  std::size_t done = 0;     // finished by this run
  std::size_t failed = 0;
  double wall_s = 0.0;
};

// Runs every unfinished task of the plan, `jobs` child processes at a time.
LocalSummary run_local(const std::filesystem::path& dir, const Plan& plan, const LocalOptions& options);

// Spawns argv[0] with argv (no shell), stdout and stderr to `log` (created, truncated), waits, and returns
// the exit code (128 + signal when killed). std::runtime_error when it cannot be started.
int spawn_and_wait(const std::vector<std::string>& argv, const std::filesystem::path& log);

// The last non-empty line of a program's output (its error, for a message).
std::string last_line(std::string text);

// This program's path (/proc/self/exe).
std::filesystem::path self_program();

}  // namespace aero2::sweep
