#include "aero2/eval/parallel_runs.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>
#include <type_traits>

extern char** environ;

namespace aero2::eval {

namespace {

// The record travels between two instances of the same executable: the samples' bytes as they are in
// memory (no conversion, hence bit-identical). The magic carries the layout's size so that a mismatch is
// refused rather than misread.
static_assert(std::is_trivially_copyable_v<rt::Sample>);
static_assert(std::is_trivially_copyable_v<hal::Fault>);
constexpr char kMagic[8] = {'A', 'E', 'R', 'O', '2', 'R', 'U', 'N'};

struct RecordHeader {
  char magic[8];
  std::uint64_t sample_size;
  std::uint64_t samples;
  std::uint64_t fallbacks;
  std::uint8_t faulted;
};

std::string errno_text() {
  return std::strerror(errno);
}

}  // namespace

bool write_run_record(std::FILE* out, const rt::VirtualRunResult& run) {
  RecordHeader h{};
  std::memcpy(h.magic, kMagic, sizeof kMagic);
  h.sample_size = sizeof(rt::Sample);
  h.samples = run.samples.size();
  h.fallbacks = run.fallbacks;
  h.faulted = run.faulted ? 1 : 0;
  if (std::fwrite(&h, sizeof h, 1, out) != 1) return false;
  if (!run.samples.empty() &&
      std::fwrite(run.samples.data(), sizeof(rt::Sample), run.samples.size(), out) != run.samples.size())
    return false;
  if (std::fwrite(&run.fault, sizeof run.fault, 1, out) != 1) return false;
  return std::fflush(out) == 0;
}

rt::VirtualRunResult read_run_record(std::string_view bytes) {
  RecordHeader h{};
  if (bytes.size() < sizeof h) throw std::runtime_error("run record: truncated header");
  std::memcpy(&h, bytes.data(), sizeof h);
  if (std::memcmp(h.magic, kMagic, sizeof kMagic) != 0 || h.sample_size != sizeof(rt::Sample))
    throw std::runtime_error("run record: not a record of this build");
  const std::size_t expected = sizeof h + h.samples * sizeof(rt::Sample) + sizeof(hal::Fault);
  if (h.samples > bytes.size() / sizeof(rt::Sample) || bytes.size() != expected)
    throw std::runtime_error("run record: " + std::to_string(bytes.size()) + " bytes, expected " +
                             std::to_string(expected));
  rt::VirtualRunResult run;
  run.samples.resize(h.samples);
  if (h.samples != 0)
    std::memcpy(run.samples.data(), bytes.data() + sizeof h, h.samples * sizeof(rt::Sample));
  std::memcpy(&run.fault, bytes.data() + sizeof h + h.samples * sizeof(rt::Sample), sizeof(hal::Fault));
  run.fault.text.back() = '\0';
  run.fallbacks = h.fallbacks;
  run.faulted = h.faulted != 0;
  return run;
}

std::pair<std::string, std::size_t> parse_worker_spec(const std::string& spec) {
  const auto colon = spec.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == spec.size())
    throw std::invalid_argument("--worker " + spec + ": expected CONTROLLER:RUN");
  std::size_t run = 0;
  for (std::size_t i = colon + 1; i < spec.size(); ++i) {
    if (spec[i] < '0' || spec[i] > '9' || run > 1000)
      throw std::invalid_argument("--worker " + spec + ": RUN must be a number");
    run = run * 10 + static_cast<std::size_t>(spec[i] - '0');
  }
  if (run >= protocol_run_count())
    throw std::invalid_argument("--worker " + spec + ": RUN must be below " +
                                std::to_string(protocol_run_count()));
  return {spec.substr(0, colon), run};
}

std::filesystem::path current_executable() {
  // The link itself, not where it points: execve resolves it in the spawning process, so the workers run
  // this very binary even when the file was rebuilt or removed meanwhile (its path would then be stale).
  return "/proc/self/exe";
}

RunFunction process_runner(std::filesystem::path executable, std::vector<std::string> worker_args) {
  return [executable = std::move(executable), worker_args = std::move(worker_args)](
             const std::string& controller, std::size_t run) {
    const std::string what = "worker " + controller + " " + protocol_run_name(run);
    std::vector<std::string> args{executable.string()};
    args.insert(args.end(), worker_args.begin(), worker_args.end());
    args.push_back("--worker");
    args.push_back(controller + ":" + std::to_string(run));
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);

    // O_CLOEXEC: a pipe made for one worker must not leak into a sibling spawned by another thread (its
    // write end held open there would keep this read from ever seeing the end of the record).
    int fds[2];
    if (::pipe2(fds, O_CLOEXEC) != 0) throw std::runtime_error(what + ": pipe: " + errno_text());
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);  // dup2 clears FD_CLOEXEC
    pid_t pid = 0;
    const int rc = ::posix_spawn(&pid, executable.c_str(), &actions, nullptr, argv.data(), environ);
    posix_spawn_file_actions_destroy(&actions);
    ::close(fds[1]);
    if (rc != 0) {
      ::close(fds[0]);
      throw std::runtime_error(what + ": cannot start " + executable.string() + ": " + std::strerror(rc));
    }
    std::string bytes;
    char buf[1 << 16];
    for (;;) {
      const ssize_t n = ::read(fds[0], buf, sizeof buf);
      if (n > 0) {
        bytes.append(buf, static_cast<std::size_t>(n));
      } else if (n == 0 || errno != EINTR) {
        break;
      }
    }
    ::close(fds[0]);
    int status = 0;
    while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
      throw std::runtime_error(what + (WIFSIGNALED(status)
                                           ? " died of signal " + std::to_string(WTERMSIG(status))
                                           : " exited with status " + std::to_string(WEXITSTATUS(status))));
    }
    try {
      return read_run_record(bytes);
    } catch (const std::runtime_error& e) {
      throw std::runtime_error(what + ": " + e.what());
    }
  };
}

}  // namespace aero2::eval
