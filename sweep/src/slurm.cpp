#include "aero2/sweep/slurm.hpp"

#include <sys/stat.h>

#include <fstream>
#include <regex>
#include <stdexcept>
#include <system_error>
#include <utility>

#include "aero2/config/config_node.hpp"

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;

// Single quotes, read back to the same text by bash and by sbatch's reading of #SBATCH lines: sbatch strips
// quotes like the shell but honours a backslash inside them too, so a quote or a backslash is written outside
// the quotes, escaped (it's → 'it'\''s', a\b → 'a'\\'b'). Newlines are refused before (check_slurm_options).
std::string quoted(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'' || c == '\\') {
      out += "'\\";
      out += c;
      out += '\'';
    } else {
      out += c;
    }
  }
  return out + "'";
}

// Slurm expands %j, %a, … in --output; a % of the folder itself is written %% ("the character %").
std::string slurm_filename(const std::string& s) {
  std::string out;
  for (char c : s) out += c == '%' ? std::string("%%") : std::string(1, c);
  return out;
}

bool is_slurm_time(const std::string& t) {
  // sbatch --time: minutes, minutes:seconds, hours:minutes:seconds, days-hours, days-hours:minutes,
  // days-hours:minutes:seconds (sbatch(1)), or no limit.
  static const std::regex format(R"(([0-9]+(:[0-9]{1,2}){0,2})|([0-9]+-[0-9]{1,2}(:[0-9]{1,2}){0,2}))");
  return std::regex_match(t, format) || t == "UNLIMITED" || t == "unlimited" || t == "infinite";
}

// "--name" or "--name=value" (one sbatch option; a value may hold anything but a line break).
bool is_sbatch_option(const std::string& l) {
  static const std::regex format(R"(--?[A-Za-z][A-Za-z0-9-]*(=.*)?)");
  return std::regex_match(l, format);
}

[[noreturn]] void refuse(const std::string& option, const std::string& why) {
  throw config::ConfigError(option + ": " + why);
}

const char* const kUnwritable = ": it cannot be written safely into the sbatch scripts";

void write_script(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
  out << text;
  if (!out.flush()) throw std::runtime_error(path.string() + ": write failed");
  out.close();
  ::chmod(path.c_str(), 0755);
}

std::string extra_lines(const SlurmOptions& o) {
  std::string s;
  for (const auto& l : o.sbatch_lines) {
    const auto eq = l.find('=');
    s += "#SBATCH " + l.substr(0, eq);
    if (eq != std::string::npos) {
      s += '=';
      s += quoted(l.substr(eq + 1));
    }
    s += "\n";
  }
  return s;
}

}  // namespace

void check_slurm_options(const fs::path& dir, const SlurmOptions& o) {
  const std::pair<const char*, const fs::path*> paths[] = {
      {"--out", &dir}, {"aero2-sweep", &o.self}, {"--eval", &o.eval_program}, {"--train", &o.train_program}};
  for (const auto& [option, path] : paths)
    if (const auto why = unwritable_reason(path->string()); !why.empty())
      refuse(option, "the path has " + why + kUnwritable);
  if (const auto why = unwritable_reason(o.time_limit); !why.empty())
    refuse("--time", "the value has " + why + kUnwritable);
  if (!is_slurm_time(o.time_limit))
    refuse("--time",
           "'" + o.time_limit +
               "' is not a Slurm time limit (minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS or "
               "UNLIMITED)");
  for (const auto& l : o.sbatch_lines) {
    if (const auto why = unwritable_reason(l); !why.empty())
      refuse("--sbatch", "an option has " + why + kUnwritable);
    if (!is_sbatch_option(l))
      refuse("--sbatch",
             "'" + l + "' is not one sbatch option (--name or --name=value, e.g. --partition=short)");
  }
}

// The scripts are built line by line (GCC 12's -Wrestrict misfires on long chains of string +).
std::string array_script(const fs::path& dir, const Plan& plan, const SlurmOptions& o) {
  if (plan.tasks.empty()) throw std::invalid_argument("a sweep without tasks has no job array");
  check_slurm_options(dir, o);
  std::string array = "0-" + std::to_string(plan.tasks.size() - 1);
  if (o.max_parallel > 0) {
    array += '%';
    array += std::to_string(o.max_parallel);
  }
  const fs::path abs = fs::absolute(dir);
  std::string s = "#!/bin/bash\n";
  s += "# aero2-sweep: one array task per variant (" + std::to_string(plan.tasks.size()) + " variants). ";
  s +=
      plan.train ? "Each trains on its variant and evaluates the policy,\n" : "Each evaluates its variant,\n";
  s += "# DIR/variants/task-NNNN.yaml with NNNN = SLURM_ARRAY_TASK_ID; a finished task is not redone.\n";
  s += "#SBATCH --job-name=aero2-sweep\n";
  s += "#SBATCH --array=" + array + "\n";
  s += "#SBATCH --ntasks=1\n";
  s += "#SBATCH --cpus-per-task=1\n";
  s += "#SBATCH --time=" + quoted(o.time_limit) + "\n";
  s += "#SBATCH --output=" + quoted(slurm_filename((abs / "slurm").string()) + "/task-%a.out") + "\n";
  s += extra_lines(o);
  s += "exec " + quoted(fs::absolute(o.self).string());
  s += " task " + quoted(abs.string());
  s += " --eval " + quoted(fs::absolute(o.eval_program).string());
  if (!o.train_program.empty()) s += " --train " + quoted(fs::absolute(o.train_program).string());
  s += "\n";
  return s;
}

std::string merge_script(const fs::path& dir, const SlurmOptions& o) {
  check_slurm_options(dir, o);
  const fs::path abs = fs::absolute(dir);
  std::string s = "#!/bin/bash\n";
  s += "# aero2-sweep: the merge, submitted with --dependency=afterok on the array (slurm/submit.sh).\n";
  s += "#SBATCH --job-name=aero2-sweep-merge\n";
  s += "#SBATCH --ntasks=1\n";
  s += "#SBATCH --cpus-per-task=1\n";
  s += "#SBATCH --time=00:30:00\n";
  s += "#SBATCH --output=" + quoted(slurm_filename((abs / "slurm").string()) + "/merge.out") + "\n";
  s += extra_lines(o);
  s += "exec " + quoted(fs::absolute(o.self).string());
  s += " merge " + quoted(abs.string()) + "\n";
  return s;
}

std::string submit_script(const fs::path& dir) {
  const fs::path d = fs::absolute(dir) / "slurm";
  std::string s = "#!/bin/bash\n";
  s += "# Submits the sweep's job array, then its merge to run once every array task succeeded.\n";
  s += "# Prints the two job ids (array, merge), one a line.\n";
  s += "set -euo pipefail\n";
  s += "array=$(sbatch --parsable " + quoted((d / "array.sbatch").string()) + ")\n";
  s += "array=${array%%;*}\n";
  s += "merge=$(sbatch --parsable --dependency=afterok:${array} " + quoted((d / "merge.sbatch").string()) +
       ")\n";
  s += "echo \"${array}\"\n";
  s += "echo \"${merge%%;*}\"\n";
  return s;
}

SlurmScripts write_slurm_scripts(const fs::path& dir, const Plan& plan, const SlurmOptions& o) {
  const fs::path s = dir / "slurm";
  std::error_code ec;
  fs::create_directories(s, ec);
  if (ec) throw std::runtime_error(s.string() + ": cannot create: " + ec.message());
  SlurmScripts out{s / "array.sbatch", s / "merge.sbatch", s / "submit.sh"};
  write_script(out.array, array_script(dir, plan, o));
  write_script(out.merge, merge_script(dir, o));
  write_script(out.submit, submit_script(dir));
  return out;
}

}  // namespace aero2::sweep
