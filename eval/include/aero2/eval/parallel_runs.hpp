// The protocol's runs in separate processes: aero2-eval starts itself once per controller × run (a worker,
// `--worker CONTROLLER:RUN`), the worker runs that one run on a fresh plant and controller exactly as
// evaluate() does in-process and writes the record to its stdout, the parent merges the records.
//
// Why processes: Ipopt with MUMPS is not thread-safe (mpc_solver.cpp serialises it process-wide), so in one
// process the MPC's runs go one after another. Separate processes solve side by side. A record crosses the
// pipe as the bytes of its samples, so the merged results are bit-for-bit those of the in-process run
// (tests/test_parallel_runs.cpp).
//
// Not real-time safe (spawns processes, allocates); evaluation only.
#pragma once

#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "aero2/eval/evaluation.hpp"

namespace aero2::eval {

// A runner for EvaluationOptions: spawns `executable worker_args… --worker CONTROLLER:RUN` per run and reads
// its record. worker_args must make the worker load the same configuration (and plant variant). Throws
// std::runtime_error naming the run when a worker cannot start, fails or writes a malformed record.
RunFunction process_runner(std::filesystem::path executable, std::vector<std::string> worker_args);

// The worker's side: writes one run's record to `out` (binary). Returns false on a write error.
bool write_run_record(std::FILE* out, const rt::VirtualRunResult& run);
// Reads a record written by write_run_record. Throws std::runtime_error on a malformed record.
rt::VirtualRunResult read_run_record(std::string_view bytes);

// "lqi:3" → {"lqi", 3}. Throws std::invalid_argument on a malformed spec or a run number out of range.
std::pair<std::string, std::size_t> parse_worker_spec(const std::string& spec);

// This process's executable for process_runner: /proc/self/exe (this very binary, even once rebuilt).
std::filesystem::path current_executable();

}  // namespace aero2::eval
