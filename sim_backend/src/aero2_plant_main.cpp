// aero2-plant: the simulated Aero 2 as a node on a CAN bus (or on a named seqpacket socket that carries the
// same frames), for hardware-in-the-loop benches and for testing a controller against a plant it cannot tell
// from the bench. docs/can.md describes the frame map, the two timing modes and the links.
//
//   aero2-plant --config FILE [--can IFACE | --seqpacket PATH | --seqpacket-fd N] [--lockstep | --realtime]
//               [--duration S] [--rt-priority N] [--quiet]
//
// --rt-priority N runs the node under SCHED_FIFO at priority N (1..99) with its memory locked, as a bench's
// I/O node would be; if the kernel refuses, the node says why on one line and runs without.
// The plant model comes from the file's plant:/model: sections, the frame map and timing from can:. Exits 0
// on SIGINT/SIGTERM or after --duration (sending a "stopped" heartbeat), 1 on a link error, 2 on a usage or
// configuration error; every error is one line on stderr.
#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "aero2/config/system_config.hpp"
#include "aero2/sim/can_plant_node.hpp"

namespace {

std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler needs a lock-free flag");

extern "C" void on_signal(int /*sig*/) {
  g_stop.store(true, std::memory_order_relaxed);
}

[[noreturn]] void usage(const char* why, int code = 2) {
  std::fprintf(
      code == 0 ? stdout : stderr,
      "aero2-plant: %s\nusage: aero2-plant --config FILE [--can IFACE | --seqpacket PATH | --seqpacket-fd N] "
      "[--lockstep | --realtime] [--duration S] [--rt-priority N] [--quiet]\n",
      why);
  std::exit(code);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace aero2;
  std::string config_file;
  std::string can_if;
  std::string seq_path;
  int seq_fd = -1;
  int timing = -1;  // -1: from the file, 0 lockstep, 1 realtime
  double duration_s = 0.0;
  bool quiet = false;
  int rt_priority = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage((a + " needs a value").c_str());
      return argv[++i];
    };
    if (a == "--config") {
      config_file = value();
    } else if (a == "--can") {
      can_if = value();
    } else if (a == "--seqpacket") {
      seq_path = value();
    } else if (a == "--seqpacket-fd") {
      const std::string v = value();
      char* end = nullptr;
      const long fd = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0' || fd < 0 || fd > 1 << 20)
        usage("--seqpacket-fd needs a file descriptor");
      seq_fd = static_cast<int>(fd);
    } else if (a == "--lockstep") {
      timing = 0;
    } else if (a == "--realtime") {
      timing = 1;
    } else if (a == "--duration") {
      const std::string v = value();
      char* end = nullptr;
      duration_s = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0' || !(duration_s > 0.0)) usage("--duration needs seconds > 0");
    } else if (a == "--rt-priority") {
      const std::string v = value();
      char* end = nullptr;
      const long p = std::strtol(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0' || p < 1 || p > 99) usage("--rt-priority needs 1..99");
      rt_priority = static_cast<int>(p);
    } else if (a == "--quiet") {
      quiet = true;
    } else if (a == "--help" || a == "-h") {
      usage("the simulated plant as a CAN node (docs/can.md)", 0);
    } else {
      usage(("unknown option " + a).c_str());
    }
  }
  if (config_file.empty()) usage("--config FILE is required");
  if ((!can_if.empty()) + (!seq_path.empty()) + (seq_fd >= 0) > 1) {
    usage("give at most one of --can, --seqpacket, --seqpacket-fd");
  }

  config::SystemConfig cfg;
  try {
    cfg = config::load_system_config(config_file);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return 2;
  }
  hal::CanParams can = cfg.can;
  if (timing == 0) {
    can.timing = hal::CanTiming::lockstep;
    can.plant.period_s = cfg.loop.base_period_s;  // lockstep: one base period per command
  } else if (timing == 1) {
    can.timing = hal::CanTiming::realtime;
  }
  if (!can_if.empty()) {
    can.link.kind = hal::CanLinkKind::socketcan;
    can.link.interface = can_if;
  } else if (!seq_path.empty() || seq_fd >= 0) {
    can.link.kind = hal::CanLinkKind::seqpacket;
    can.link.seqpacket_path = seq_path;
    can.link.seqpacket_fd = seq_fd;
  }

  if (rt_priority > 0) {
    sched_param sp{};
    sp.sched_priority = rt_priority;
    if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
      std::fprintf(stderr,
                   "aero2-plant: warning: SCHED_FIFO %d refused (%s): running without; grant CAP_SYS_NICE or "
                   "LimitRTPRIO\n",
                   rt_priority, strerrordesc_np(errno));
    } else if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
      std::fprintf(stderr, "aero2-plant: warning: mlockall refused (%s): raise RLIMIT_MEMLOCK\n",
                   strerrordesc_np(errno));
    }
  }
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  std::signal(SIGPIPE, SIG_IGN);
  std::thread timer;
  if (duration_s > 0.0) {
    timer = std::thread([duration_s]() {
      const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(duration_s);
      while (!g_stop.load() && std::chrono::steady_clock::now() < end) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      g_stop.store(true);
    });
  }

  int rc = 0;
  sim::CanPlantNode node(can, cfg.sim.plant, cfg.sim.initial);
  const auto ids = sim::CanPlantNode::accepted_ids(can.map);
  const char* timing_name = hal::to_string(can.timing);
  try {
    if (can.link.kind == hal::CanLinkKind::seqpacket && can.link.seqpacket_fd < 0) {
      hal::SeqpacketListener listener(can.link.seqpacket_path);
      if (!quiet) {
        std::printf("aero2-plant: listening at seqpacket:%s (%s, period %.3g ms)\n", listener.path().c_str(),
                    timing_name, can.plant.period_s * 1e3);
        std::fflush(stdout);
      }
      node.serve(listener, g_stop);
    } else {
      std::unique_ptr<hal::CanLink> link;
      if (can.link.kind == hal::CanLinkKind::socketcan) {
        link = hal::SocketCanLink::open(can.link.interface, ids);
      } else {
        link = hal::SeqpacketLink::adopt(can.link.seqpacket_fd, ids);
      }
      if (!quiet) {
        std::printf("aero2-plant: serving %s (%s, period %.3g ms)\n", link->describe(), timing_name,
                    can.plant.period_s * 1e3);
        std::fflush(stdout);
      }
      const auto end = node.serve(*link, g_stop);
      if (end == sim::CanPlantNode::End::link_error) {
        std::fprintf(stderr, "aero2-plant: %s failed: %s\n", link->describe(),
                     strerrordesc_np(link->last_error()));
        rc = 1;
      }
    }
  } catch (const hal::CanLinkError& e) {
    std::fprintf(stderr, "aero2-plant: %s\n", e.what());
    rc = 1;
  }
  g_stop.store(true);
  if (timer.joinable()) timer.join();
  if (!quiet) {
    const auto s = node.stats();
    std::printf(
        "aero2-plant: stopped: %llu commands, %llu measurements, %llu sessions, %llu overruns, "
        "%llu command timeouts\n",
        static_cast<unsigned long long>(s.commands), static_cast<unsigned long long>(s.measurements),
        static_cast<unsigned long long>(s.sessions), static_cast<unsigned long long>(s.overruns),
        static_cast<unsigned long long>(s.command_timeouts));
  }
  return rc;
}
