// aero2-sweep: parameter studies over the evaluation protocol, locally, on Slurm or as a Kubernetes Indexed
// Job (docs/sweeps.md).
//
// Exit codes: 0 done (faulted runs are results: marked in the table, not errors), 1 a task failed, tasks are
// missing at a merge, or an I/O error; 2 a usage or configuration error (before any task runs).
#include <spdlog/spdlog.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "aero2/base/log.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/config/program_exit.hpp"
#include "aero2/sweep/merge.hpp"
#include "aero2/sweep/plan.hpp"
#include "aero2/sweep/runner.hpp"
#include "aero2/sweep/slurm.hpp"

namespace {

namespace fs = std::filesystem;
using namespace aero2::sweep;

void print_merge(const fs::path& dir, const MergeResult& m) {
  spdlog::info("merged {} rows ({} faulted, {} trainings failed, {} not run) into {} and {}", m.rows.size(),
               m.faulted, m.failed, m.missing, (dir / "merged.csv").string(), (dir / "merged.md").string());
}

Plan expand_into(const fs::path& sweep_file, const fs::path& dir, const fs::path& train_program) {
  const SweepSpec spec = load_sweep(sweep_file);
  const Plan plan = expand(spec);
  write_plan(spec, plan, dir, train_program);
  return plan;
}

}  // namespace

int main(int argc, char** argv) {
  aero2::log::init("aero2-sweep");  // progress and problems on stderr (the journal under systemd)
  std::string sweep_file, dir;
  std::string eval_program, train_program;
  unsigned jobs = 1;
  std::optional<std::size_t> index;
  SlurmOptions slurm;
  bool submit = false;

  CLI::App app{
      "Parameter sweeps over the evaluation protocol: a sweep file (a base configuration and a grid or\n"
      "random samples of its keys) is expanded into one variant configuration per task in DIR; each task\n"
      "runs aero2-eval on its variant for every listed controller, or (a training sweep) aero2-train on\n"
      "its variant and aero2-eval on the policy it trained.",
      "aero2-sweep"};
  aero2::cli::configure(app);
  app.footer(
      "Exit codes: 0 done (faulted runs are results), 1 a task failed, tasks missing at a merge or an I/O\n"
      "error, 2 usage or configuration (before any task runs).");
  app.require_subcommand(1);
  const std::string eval_help = "The aero2-eval to run (default: the one beside aero2-sweep)";
  const std::string train_help = "The aero2-train of a training sweep (default: the one beside aero2-sweep)";

  auto* expand_cmd =
      app.add_subcommand("expand", "Write DIR/plan.json and DIR/variants/ and check every variant");
  expand_cmd->add_option("sweep", sweep_file, "Sweep file (YAML)")->type_name("SWEEP")->required();
  expand_cmd->add_option("--out", dir, "Output folder")->type_name("DIR")->required();
  expand_cmd->add_option("--train", train_program, train_help)->type_name("FILE");

  auto* run_cmd =
      app.add_subcommand("run", "Run every unfinished task here, N processes at a time, then merge");
  run_cmd->add_option("sweep", sweep_file, "Sweep file (YAML)")->type_name("SWEEP")->required();
  run_cmd->add_option("--out", dir, "Output folder")->type_name("DIR")->required();
  run_cmd->add_option("--jobs", jobs, "Tasks at a time")
      ->type_name("N")
      ->check(CLI::Range(1U, 256U).description(""))
      ->capture_default_str();
  run_cmd->add_option("--eval", eval_program, eval_help)->type_name("FILE");
  run_cmd->add_option("--train", train_program, train_help)->type_name("FILE");

  auto* task_cmd = app.add_subcommand(
      "task", "Run one task (index from --index, SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX)");
  task_cmd->add_option("dir", dir, "The expanded sweep's output folder")->type_name("DIR")->required();
  task_cmd->add_option("--index", index, "Task index")->type_name("I");
  task_cmd->add_option("--eval", eval_program, eval_help)->type_name("FILE");
  task_cmd->add_option("--train", train_program, train_help)->type_name("FILE");

  auto* slurm_cmd =
      app.add_subcommand("slurm", "Write an sbatch job array and a dependent merge job into DIR/slurm");
  slurm_cmd->add_option("sweep", sweep_file, "Sweep file (YAML)")->type_name("SWEEP")->required();
  slurm_cmd->add_option("--out", dir, "Output folder on a file system the nodes share")
      ->type_name("DIR")
      ->required();
  slurm_cmd->add_option("--max-parallel", slurm.max_parallel, "Array tasks at a time (%M; 0: no limit)")
      ->type_name("M")
      ->capture_default_str();
  slurm_cmd->add_option("--time", slurm.time_limit, "Time limit of an array task")
      ->type_name("T")
      ->capture_default_str();
  slurm_cmd->add_option("--sbatch", slurm.sbatch_lines, "An extra #SBATCH option (repeatable)")
      ->type_name("OPT");
  slurm_cmd->add_option("--eval", eval_program, eval_help)->type_name("FILE");
  slurm_cmd->add_option("--train", train_program, train_help)->type_name("FILE");
  slurm_cmd->add_flag("--submit", submit, "Also submit: run DIR/slurm/submit.sh (sbatch on PATH)");

  auto* merge_cmd = app.add_subcommand("merge", "Write DIR/merged.csv, DIR/merged.md and the figures");
  merge_cmd->add_option("dir", dir, "The sweep's output folder")->type_name("DIR")->required();

  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;

  return aero2::config::run_program([&] {
    const fs::path self = self_program();
    const fs::path eval =
        eval_program.empty() ? self.parent_path() / "aero2-eval" : fs::absolute(eval_program);
    const fs::path train =
        train_program.empty() ? self.parent_path() / "aero2-train" : fs::absolute(train_program);
    const fs::path out = fs::absolute(dir);
    // DIR goes into plan.json, the logs and the Slurm scripts: a line break there is refused, never written.
    if (const auto why = unwritable_reason(out.string()); !why.empty())
      throw aero2::config::ConfigError((*task_cmd || *merge_cmd ? "DIR" : "--out") +
                                       std::string(": the path has ") + why +
                                       " (it cannot be written safely into the sweep's files and scripts)");
    if (*expand_cmd) {
      const Plan plan = expand_into(sweep_file, out, train);
      std::printf("%zu tasks (0..%zu) in %s\n", plan.tasks.size(), plan.tasks.size() - 1, out.c_str());
      return 0;
    }
    if (*run_cmd) {
      const Plan plan = expand_into(sweep_file, out, train);
      const auto s = run_local(out, plan, {jobs, self, eval, true, train});
      spdlog::info("{} finished now, {} before, {} failed; wall time {:.2f} s with --jobs {}", s.done,
                   s.skipped, s.failed, s.wall_s, jobs);
      if (s.failed > 0) return 1;
      print_merge(out, write_merge(out));
      return 0;
    }
    if (*task_cmd) {
      if (!index) index = index_from_environment();
      if (!index) {
        spdlog::error(
            "task: no index (--index, SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX); run with --help "
            "for more information");
        return aero2::cli::kUsageError;
      }
      return run_task(out, *index, eval, train);
    }
    if (*slurm_cmd) {
      slurm.self = self;
      slurm.eval_program = eval;
      slurm.train_program = train;
      check_slurm_options(out, slurm);  // before anything is written
      const Plan plan = expand_into(sweep_file, out, train);
      if (!plan.train) slurm.train_program.clear();
      const auto scripts = write_slurm_scripts(out, plan, slurm);
      std::printf("%s\n%s\n%s\n", scripts.array.c_str(), scripts.merge.c_str(), scripts.submit.c_str());
      if (submit) {
        // submit.sh prints the array's and the merge's job ids; they are kept in submit.log too.
        const fs::path log = out / "slurm" / "submit.log";
        const int rc = spawn_and_wait({"/bin/bash", scripts.submit.string()}, log);
        std::ifstream in(log);
        std::ostringstream text;
        text << in.rdbuf();
        std::printf("%s", text.str().c_str());
        if (rc != 0) {
          spdlog::error("submission failed (exit {}): see {}", rc, log.string());
          return 1;
        }
      }
      return 0;
    }
    if (*merge_cmd) {
      const auto m = write_merge(out);
      print_merge(out, m);
      return m.missing > 0 ? 1 : 0;
    }
    return 1;
  });
}
