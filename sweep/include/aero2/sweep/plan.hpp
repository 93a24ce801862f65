// A sweep: a base configuration and the values of some of its keys, expanded into one variant configuration
// per task (docs/sweeps.md). The expansion is a pure function of the sweep file and the base file, so the
// same sweep gives the same task indices on every machine (a laptop, a Slurm array, a Kubernetes Indexed
// Job).
//
// The output folder (DIR) holds everything a task needs, so that `task`, `run` and `merge` read DIR alone:
//   DIR/plan.json              the keys, the controllers and every task's values, by task index
//   DIR/variants/task-NNNN.yaml  the base configuration with the task's values set
//   DIR/tasks/task-NNNN/       the task's results (runner.hpp)
//
// A sweep's tasks are evaluations of configured controllers (the base is a system configuration, each task
// runs aero2-eval on its variant), or PPO training runs (the base is a training configuration under `train:`;
// each task runs aero2-train on its variant, then aero2-eval on the policy it wrote).
//
// Not real-time code (allocates, reads files).
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace aero2::sweep {

// A grid axis: a dotted configuration key (plant.imbalance, controllers.lqi.R, controllers.lqi.Q.2 for an
// element of a list) and its values, as written in the sweep file (numbers keep their text: 0.10 stays 0.10).
struct GridAxis {
  std::string key;
  std::vector<std::string> values;
};

// A random axis: each sample draws the key uniformly from [lo, hi], or log-uniformly when log is set.
struct RandomAxis {
  std::string key;
  double lo = 0.0;
  double hi = 0.0;
  bool log = false;
};

// The training of a training sweep: aero2-train's --steps and --seed for every task (the keys `steps` and
// `seed` of a grid override them per task), and the system configuration the trained policy is evaluated on.
struct TrainingSpec {
  std::string steps;               // aero2-train --steps (text of a whole number)
  std::string seed;                // aero2-train --seed
  std::filesystem::path evaluate;  // absolute; empty: the variant's own `system:`
};

// The grid keys of a training sweep that are aero2-train arguments rather than keys of the training file.
inline constexpr const char* kTrainSeedKey = "seed";
inline constexpr const char* kTrainStepsKey = "steps";
// The name the trained policy is evaluated under (aero2-eval --policy trained=FILE): the table's controller.
inline constexpr const char* kTrainedPolicyName = "trained";

struct SweepSpec {
  std::filesystem::path file;  // the sweep file
  std::filesystem::path base;  // the base configuration (absolute): a system or, with `train`, a training one
  std::vector<std::string> controllers;  // {kTrainedPolicyName} for a training sweep
  // `profiles:` reference profiles every task also runs each controller on (aero2-eval --profile): a
  // built-in name (paper_80s, step_20, ...) or a profile file, absolute; empty: the protocol only.
  std::vector<std::string> profiles;
  std::optional<TrainingSpec> train;                     // set: a training sweep
  std::vector<std::pair<std::string, std::string>> set;  // fixed values for every variant
  std::vector<GridAxis> grid;                            // the cartesian product, the last key fastest
  std::size_t samples = 0;                               // random: the number of variants ...
  std::uint64_t seed = 0;                                // ... drawn from this seed
  std::vector<RandomAxis> random;
  // Each key of `set`, `grid` or `random`, in file order, and where the sweep file writes it
  // ("FILE:LINE:COLUMN: grid.KEY"): a variant's error in that key is reported there (issue 25).
  std::vector<std::pair<std::string, std::string>> key_where;
};

// Parses a sweep file strictly (unknown keys, a missing base, an empty grid are ConfigErrors naming file,
// line and key).
SweepSpec load_sweep(const std::filesystem::path& file);

struct Task {
  std::size_t index = 0;
  std::vector<std::string> values;  // one per Plan::keys
};

struct Plan {
  std::string kind;  // "grid" or "random"
  std::vector<std::string> keys;
  std::vector<std::string> controllers;
  std::vector<std::string> profiles;  // SweepSpec::profiles; plan.json has the key only when there are any
  std::vector<Task> tasks;
  std::optional<TrainingSpec> train;  // set: every task trains a policy, then evaluates it
};

// aero2-train's --steps and --seed for a task of a training plan: the swept value of `steps` / `seed`, else
// the plan's.
struct TrainArguments {
  std::string steps;
  std::string seed;
};
TrainArguments train_arguments(const Plan& plan, const Task& task);

Plan expand(const SweepSpec& spec);

// The variant configuration of one task: the base with the fixed values and the task's values set (in a
// training sweep, all but `seed` and `steps`, which are aero2-train arguments, named in the header), relative
// file paths of the base made absolute (the variant lives in another folder). Throws ConfigError naming the
// key when a dotted key cannot be set (it goes through a scalar, or indexes past a list's end).
std::string variant_yaml(const SweepSpec& spec, const Plan& plan, const Task& task);

// Writes plan.json and every variant, after checking each variant loads as a system configuration with its
// controllers configured (a ConfigError names the variant and the key); a training variant is checked by
// `train_program --check` (aero2-train) with the task's own arguments. A DIR that already holds the same plan
// is reused (resuming); one that holds a different plan is refused (std::runtime_error).
void write_plan(const SweepSpec& spec, const Plan& plan, const std::filesystem::path& dir,
                const std::filesystem::path& train_program = {});

// Reads DIR/plan.json (std::runtime_error naming the file when missing or malformed).
Plan read_plan(const std::filesystem::path& dir);
std::string plan_json(const Plan& plan);

std::string task_name(std::size_t index);  // "task-0003"
// A `profiles:` entry's name in the results: a built-in name as it is, a file's name without the extension.
std::string profile_entry_name(const std::string& entry);
std::filesystem::path variant_path(const std::filesystem::path& dir, std::size_t index);
std::filesystem::path task_dir(const std::filesystem::path& dir, std::size_t index);

// Why `text` cannot be written safely into a line of a generated file (a variant's header comment, a line of
// array.sbatch): its first line break (LF, CR, NEL U+0085, U+2028, U+2029 — YAML 1.1 readers break lines at
// the last three too) or other control character (C0, DEL, C1), with its code point and byte position; empty
// when it can. A sweep file's key or value, an option or a path that has one is refused, never escaped: no
// configuration value or path needs one.
std::string unwritable_reason(std::string_view text);

// The text of a number that reads back as the same double (shortest round trip).
std::string number_text(double v);

// The whole file as bytes; throws std::runtime_error naming the file when it cannot be opened.
std::string read_text(const std::filesystem::path& path);

}  // namespace aero2::sweep
