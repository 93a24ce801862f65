// The Slurm path of a sweep: an sbatch job-array script (one array task per variant, each running
// `aero2-sweep task DIR` on the index Slurm gives it in SLURM_ARRAY_TASK_ID) and a merge job that runs after
// every array task succeeded (--dependency=afterok). DIR must be on a file system every node sees at the
// same path (the scripts use absolute paths).
//
// Not real-time code.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "aero2/sweep/plan.hpp"

namespace aero2::sweep {

struct SlurmOptions {
  unsigned max_parallel = 0;              // %M of --array=0-K%M (0: no limit)
  std::vector<std::string> sbatch_lines;  // extra "#SBATCH ..." options, e.g. "--partition=short"
  std::string time_limit = "01:00:00";    // per array task
  std::filesystem::path self;             // aero2-sweep (absolute)
  std::filesystem::path eval_program;     // aero2-eval (absolute)
  std::filesystem::path train_program;    // aero2-train (absolute) for a training sweep, else empty
};

struct SlurmScripts {
  std::filesystem::path array;   // DIR/slurm/array.sbatch
  std::filesystem::path merge;   // DIR/slurm/merge.sbatch
  std::filesystem::path submit;  // DIR/slurm/submit.sh: submits both, prints the two job ids
};

// Refuses (ConfigError naming the option) what cannot be written safely into the scripts: a DIR or program
// path with a line break or control character (unwritable_reason), a --time that is not a Slurm time limit,
// an
// --sbatch that is not one option (--name or --name=value, no line break). aero2-sweep checks this before it
// writes anything; array_script and merge_script check it again.
void check_slurm_options(const std::filesystem::path& dir, const SlurmOptions& options);

// The script texts (pure, for the tests) and writing them into DIR/slurm/. Every path and every value from
// outside is quoted, in a form that both bash and sbatch's reading of #SBATCH lines take back to the same
// text (single quotes; a quote or a backslash outside them, escaped); a % of DIR in --output is doubled so
// that Slurm's filename patterns do not expand it.
std::string array_script(const std::filesystem::path& dir, const Plan& plan, const SlurmOptions& options);
std::string merge_script(const std::filesystem::path& dir, const SlurmOptions& options);
std::string submit_script(const std::filesystem::path& dir);
SlurmScripts write_slurm_scripts(const std::filesystem::path& dir, const Plan& plan,
                                 const SlurmOptions& options);

}  // namespace aero2::sweep
