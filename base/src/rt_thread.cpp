#include "aero2/base/rt_thread.hpp"

#include <sched.h>
#include <sys/mman.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>

namespace aero2::base {

namespace {

constexpr int kCapIpcLock = 14;
constexpr int kCapSysNice = 23;

// The effective capability set of this process, from /proc (no libcap dependency).
bool has_capability(int cap) {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("CapEff:", 0) == 0) {
      const unsigned long long bits = std::stoull(line.substr(7), nullptr, 16);
      return ((bits >> cap) & 1ULL) != 0;
    }
  }
  return false;
}

std::string proc_status_field(const char* key) {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind(key, 0) == 0) {
      const auto first = line.find_first_not_of(" \t", std::strlen(key));
      return first == std::string::npos ? std::string() : line.substr(first);
    }
  }
  return "?";
}

std::string limit_text(rlim_t v, bool kib) {
  if (v == RLIM_INFINITY) return "unlimited";
  return kib ? std::to_string(v / 1024) + " KiB" : std::to_string(v);
}

std::string explain_mlock_failure(int err) {
  rlimit lim{};
  getrlimit(RLIMIT_MEMLOCK, &lim);
  std::string text = "mlockall(MCL_CURRENT|MCL_FUTURE) refused (" + std::string(std::strerror(err)) + "): ";
  if (has_capability(kCapIpcLock)) {
    text += "CAP_IPC_LOCK is held, so the system is out of lockable memory";
  } else {
    text += "RLIMIT_MEMLOCK is " + limit_text(lim.rlim_cur, true) + ", the process maps " +
            proc_status_field("VmSize:") +
            ", and it has no CAP_IPC_LOCK; set LimitMEMLOCK=infinity in the unit or `ulimit -l unlimited`";
  }
  return text;
}

std::string explain_sched_failure(int err, int priority) {
  rlimit lim{};
  getrlimit(RLIMIT_RTPRIO, &lim);
  std::string text =
      "SCHED_FIFO priority " + std::to_string(priority) + " refused (" + std::strerror(err) + "): ";
  if (err == EPERM) {
    if (has_capability(kCapSysNice)) {
      text +=
          "CAP_SYS_NICE is held, so the control group has no real-time budget (cpu.rt_runtime_us is 0 under "
          "CONFIG_RT_GROUP_SCHED); run the daemon in a cgroup with an RT budget";
    } else {
      text += "no CAP_SYS_NICE and RLIMIT_RTPRIO is " + limit_text(lim.rlim_cur, false) +
              "; set LimitRTPRIO=" + std::to_string(priority) + " in the unit or `ulimit -r " +
              std::to_string(priority) + "`";
    }
  } else {
    text += "priority outside the SCHED_FIFO range " + std::to_string(sched_get_priority_min(SCHED_FIFO)) +
            ".." + std::to_string(sched_get_priority_max(SCHED_FIFO));
  }
  return text;
}

}  // namespace

void name_thread(pthread_t thread, std::string_view name) noexcept {
  char text[16] = {};  // the kernel's TASK_COMM_LEN, with the terminating 0
  const std::size_t n = name.size() < sizeof text - 1 ? name.size() : sizeof text - 1;
  std::memcpy(text, name.data(), n);
  (void)pthread_setname_np(thread, text);
}

bool try_set_fifo_priority(pthread_t thread, int priority) noexcept {
  sched_param sp{};
  sp.sched_priority = priority;
  return priority > 0 && pthread_setschedparam(thread, SCHED_FIFO, &sp) == 0;
}

std::optional<std::string> set_fifo_priority(pthread_t thread, int priority) {
  sched_param sp{};
  sp.sched_priority = priority;
  const int rc = pthread_setschedparam(thread, SCHED_FIFO, &sp);
  if (rc == 0) return std::nullopt;
  return explain_sched_failure(rc, priority);
}

void set_time_shared(pthread_t thread) noexcept {
  sched_param sp{};
  sp.sched_priority = 0;
  (void)pthread_setschedparam(thread, SCHED_OTHER, &sp);
}

std::optional<std::string> pin_to_cpu(pthread_t thread, int cpu) {
  const long online = sysconf(_SC_NPROCESSORS_ONLN);
  int rc = EINVAL;
  if (cpu >= 0 && cpu < CPU_SETSIZE) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(static_cast<std::size_t>(cpu), &set);
    rc = pthread_setaffinity_np(thread, sizeof set, &set);
  }
  if (rc == 0) return std::nullopt;
  return "CPU affinity to CPU " + std::to_string(cpu) + " refused (" + std::strerror(rc) +
         "): the CPU is not online or not in the allowed set (" + std::to_string(online) + " CPUs online)";
}

std::optional<std::string> keep_off_cpu(pthread_t thread, int cpu) {
  const long cpus = sysconf(_SC_NPROCESSORS_ONLN);
  if (cpu < 0 || cpus < 2 || cpu >= cpus) return std::nullopt;
  cpu_set_t set;
  CPU_ZERO(&set);
  for (long c = 0; c < cpus && c < CPU_SETSIZE; ++c) {
    if (c != cpu) CPU_SET(static_cast<std::size_t>(c), &set);
  }
  const int rc = pthread_setaffinity_np(thread, sizeof set, &set);
  if (rc == 0) return std::nullopt;
  return "cannot keep the non-RT threads off CPU " + std::to_string(cpu) + " (" + std::strerror(rc) + ")";
}

std::optional<std::string> lock_all_memory() {
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) return std::nullopt;
  return explain_mlock_failure(errno);
}

}  // namespace aero2::base
