#include "aero2/sweep/runner.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <spdlog/spdlog.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "aero2/base/json_depth.hpp"
#include "aero2/config/config_node.hpp"

extern char** environ;

namespace aero2::sweep {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

fs::path status_path(const fs::path& dir, std::size_t index) {
  return task_dir(dir, index) / "status.json";
}

// Starts argv[0] (an absolute or relative path, no PATH search) with stdout and stderr to `log`.
pid_t spawn(const std::vector<std::string>& argv, const fs::path& log) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0) throw std::runtime_error(argv[0] + ": cannot start: " + std::strerror(rc));
  return pid;
}

int exit_code(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 255;
}

// The file's bytes, or "" when it cannot be read (a task that failed before writing it).
std::string read_text_or_empty(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Whether an aero2-eval that exited 1 left a summary with a faulted run (a result) rather than failing.
bool summary_has_fault(const fs::path& summary) {
  std::error_code ec;
  if (!fs::is_regular_file(summary, ec)) return false;
  const std::string text = read_text_or_empty(summary);
  if (base::json_nesting_depth(text) > 16) return false;
  const auto j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.contains("controllers") || !j["controllers"].is_object()) return false;
  for (const auto& [name, c] : j["controllers"].items())
    if (c.is_object() && c.value("faulted", false)) return true;
  return false;
}

void write_atomically(const fs::path& path, const std::string& text) {
  fs::path tmp = path;
  tmp += ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << text;
    if (!out.flush()) throw std::runtime_error(tmp.string() + ": write failed");
  }
  fs::rename(tmp, path);
}

// The system configuration a training variant trains on (its `system:`, absolute in a variant): where the
// trained policy is evaluated unless the sweep names another.
fs::path training_system(const fs::path& variant) {
  const auto doc = config::ConfigDocument::load_file(variant);
  return doc.root().file("system", true);
}

}  // namespace

std::string last_line(std::string text) {
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  const auto nl = text.rfind('\n');
  return nl == std::string::npos ? text : text.substr(nl + 1);
}

std::optional<std::size_t> index_from_environment() {
  for (const char* name : {"SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"}) {
    const char* v = std::getenv(name);
    if (v == nullptr || *v == '\0') continue;
    char* end = nullptr;
    errno = 0;
    const unsigned long long n = std::strtoull(v, &end, 10);
    if (errno != 0 || *end != '\0' || *v == '-')
      throw std::runtime_error(std::string(name) + "='" + v + "' is not a task index");
    return static_cast<std::size_t>(n);
  }
  return std::nullopt;
}

bool task_finished(const fs::path& dir, std::size_t index) {
  std::error_code ec;
  return fs::is_regular_file(status_path(dir, index), ec);
}

int spawn_and_wait(const std::vector<std::string>& argv, const fs::path& log) {
  const pid_t pid = spawn(argv, log);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) throw std::runtime_error(argv[0] + ": waitpid: " + std::strerror(errno));
  }
  return exit_code(status);
}

fs::path self_program() {
  return fs::read_symlink("/proc/self/exe");
}

int run_task(const fs::path& dir, std::size_t index, const fs::path& eval_program,
             const fs::path& train_program) {
  const Plan plan = read_plan(dir);
  if (index >= plan.tasks.size())
    throw std::runtime_error("task index " + std::to_string(index) + " is outside the sweep's " +
                             std::to_string(plan.tasks.size()) + " tasks (0.." +
                             std::to_string(plan.tasks.size() - 1) + ")");
  if (task_finished(dir, index)) {
    spdlog::info("{} already finished, not redone", task_name(index));
    return 0;
  }
  const fs::path out = task_dir(dir, index);
  std::error_code ec;
  fs::remove_all(out, ec);  // what an interrupted attempt left
  fs::create_directories(out, ec);
  if (ec) throw std::runtime_error(out.string() + ": cannot create: " + ec.message());
  nlohmann::json status;
  status["task"] = task_name(index);
  // What aero2-eval runs: the variant's controllers, or the policy this task trains.
  fs::path eval_config = variant_path(dir, index);
  std::vector<std::string> policy_args;
  if (plan.train) {
    if (train_program.empty()) throw std::logic_error("run_task: a training sweep needs aero2-train");
    const auto a = train_arguments(plan, plan.tasks[index]);
    const fs::path policy = out / "policy.safetensors";
    // One thread (the result does not depend on it); no checkpoints (a killed task starts afresh); the
    // protocol is run below by aero2-eval, as for every other sweep.
    const int rc = spawn_and_wait(
        {train_program.string(), "--config", variant_path(dir, index).string(), "--steps", a.steps, "--seed",
         a.seed, "--out", policy.string(), "--summary", (out / "train.json").string(), "--threads", "1",
         "--checkpoint-every", "0", "--no-protocol", "--quiet"},
        out / "train.log");
    status["training"] = {{"exit", rc}, {"steps", a.steps}, {"seed", a.seed}};
    if (rc == 1) {
      // The trainer ended with an error of its own (a non-finite loss, a refused value): a result, marked.
      status["training"]["error"] = last_line(read_text_or_empty(out / "train.log"));
      status["controllers"] = nlohmann::json::object();
      write_atomically(status_path(dir, index), status.dump(1) + "\n");
      return 0;
    }
    if (rc != 0) {
      spdlog::error("{}: aero2-train exited with {}, see {}", task_name(index), rc,
                    (out / "train.log").string());
      return 1;
    }
    eval_config =
        plan.train->evaluate.empty() ? training_system(variant_path(dir, index)) : plan.train->evaluate;
    policy_args = {"--policy", std::string(kTrainedPolicyName) + "=" + policy.string()};
  }
  nlohmann::json results = nlohmann::json::object();
  for (const auto& c : plan.controllers) {
    const fs::path log = out / (c + ".log");
    // One worker thread: the parallelism is in the processes (--jobs, the array), and MUMPS is not
    // thread-safe. No per-run CSVs or figures: the merge reads summary.json.
    std::vector<std::string> argv{
        eval_program.string(), "--config", eval_config.string(), "--controller", c,   "--out",
        (out / c).string(),    "--no-csv", "--no-figures",       "--threads",    "1", "--quiet"};
    argv.insert(argv.end(), policy_args.begin(), policy_args.end());
    const int rc = spawn_and_wait(argv, log);
    const bool faulted = rc == 1 && summary_has_fault(out / c / "summary.json");
    if (rc != 0 && !faulted) {
      spdlog::error("{}: {}: aero2-eval exited with {}, see {}", task_name(index), c, rc, log.string());
      return 1;
    }
    results[c] = {{"exit", rc}, {"faulted", faulted}};
    if (!plan.profiles.empty()) {
      // The sweep's reference profiles: a second run, its profiles.json beside the protocol's summary.
      std::vector<std::string> pargv{
          eval_program.string(),           "--config", eval_config.string(), "--controller", c,   "--out",
          (out / c / "profiles").string(), "--no-csv", "--no-figures",       "--threads",    "1", "--quiet"};
      pargv.insert(pargv.end(), policy_args.begin(), policy_args.end());
      for (const auto& p : plan.profiles) {
        pargv.push_back("--profile");
        pargv.push_back(p);
      }
      const fs::path plog = out / (c + ".profiles.log");
      const int prc = spawn_and_wait(pargv, plog);
      if (prc != 0 && prc != 1) {  // 1: a run faulted, a result (marked in profiles.json)
        spdlog::error("{}: {}: aero2-eval --profile exited with {}, see {}", task_name(index), c, prc,
                      plog.string());
        return 1;
      }
      results[c]["profiles_exit"] = prc;
    }
  }
  status["controllers"] = results;
  write_atomically(status_path(dir, index), status.dump(1) + "\n");
  return 0;
}

LocalSummary run_local(const fs::path& dir, const Plan& plan, const LocalOptions& options) {
  LocalSummary summary;
  const auto start = Clock::now();
  std::vector<std::size_t> todo;
  for (const auto& t : plan.tasks) {
    if (task_finished(dir, t.index)) {
      ++summary.skipped;
    } else {
      todo.push_back(t.index);
    }
  }
  const unsigned jobs = std::max(1U, options.jobs);
  if (options.progress)
    spdlog::info("{} tasks: {} finished before, {} to run, {} at a time", plan.tasks.size(), summary.skipped,
                 todo.size(), jobs);
  std::error_code ec;
  fs::create_directories(dir / "logs", ec);
  struct Running {
    std::size_t index;
    Clock::time_point started;
  };
  std::map<pid_t, Running> running;
  std::size_t next = 0;
  while (next < todo.size() || !running.empty()) {
    while (next < todo.size() && running.size() < jobs) {
      const std::size_t index = todo[next++];
      std::vector<std::string> argv{
          options.self.string(),        "task", dir.string(), "--index", std::to_string(index), "--eval",
          options.eval_program.string()};
      if (plan.train) {
        argv.push_back("--train");
        argv.push_back(options.train_program.string());
      }
      const pid_t pid = spawn(argv, dir / "logs" / (task_name(index) + ".log"));
      running[pid] = {index, Clock::now()};
    }
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(std::string("waitpid: ") + std::strerror(errno));
    }
    auto it = running.find(pid);
    if (it == running.end()) continue;
    const int rc = exit_code(status);
    const double wall = std::chrono::duration<double>(Clock::now() - it->second.started).count();
    const std::size_t index = it->second.index;
    running.erase(it);
    (rc == 0 ? summary.done : summary.failed) += 1;
    if (options.progress) {
      spdlog::info("[{}/{}] {} {} in {:.1f} s ({} running, {} failed)",
                   summary.skipped + summary.done + summary.failed, plan.tasks.size(), task_name(index),
                   rc == 0 ? "finished" : "FAILED", wall, running.size(), summary.failed);
      if (rc != 0)
        spdlog::error("{} exited with {}: see {}", task_name(index), rc,
                      (dir / "logs" / (task_name(index) + ".log")).string());
    }
  }
  summary.wall_s = std::chrono::duration<double>(Clock::now() - start).count();
  return summary;
}

}  // namespace aero2::sweep
