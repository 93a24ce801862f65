// aero2-plant: the simulated Aero 2 as a node on a CAN bus (or on a named seqpacket socket that carries the
// same frames), for hardware-in-the-loop benches and for testing a controller against a plant it cannot tell
// from the bench. docs/can.md describes the frame map, the two timing modes and the links.
// docs/can.md shows its --help.
//
// --rt-priority N runs the node under SCHED_FIFO at priority N (1..99) with its memory locked, as a bench's
// I/O node would be; if the kernel refuses, the node logs why (a warning) and runs without.
// The plant model comes from the file's plant:/model: sections, the frame map and timing from can:. Exits 0
// on SIGINT/SIGTERM or after --duration (sending a "stopped" heartbeat), 1 on a link error, 2 on a usage or
// configuration error; every error is one log entry (stderr, or the journal under systemd; a usage error adds
// a line pointing at --help).
#include <pthread.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

#include "aero2/base/log.hpp"
#include "aero2/base/rt_thread.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/sim/can_plant_node.hpp"
#include "aero2/system/system_config.hpp"

namespace {

std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free, "the signal handler needs a lock-free flag");

extern "C" void on_signal(int /*sig*/) {
  g_stop.store(true, std::memory_order_relaxed);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace aero2;
  log::init("aero2-plant");
  std::string log_level;
  std::string config_file;
  std::string can_if;
  std::string seq_path;
  int seq_fd = -1;
  double duration_s = 0.0;
  bool quiet = false;
  int rt_priority = 0;
  bool lockstep = false, realtime = false;
  CLI::App app{"The simulated Aero 2 as a node on a CAN bus or a seqpacket socket (docs/can.md).",
               "aero2-plant"};
  cli::configure(app);
  app.footer(
      "Exit codes: 0 stopped by SIGINT/SIGTERM or after --duration, 1 a link error, 2 usage or "
      "configuration.");
  app.add_option("--config", config_file, "System configuration (YAML): plant, model and can sections")
      ->type_name("FILE")
      ->required();
  auto* can_opt = app.add_option("--can", can_if, "SocketCAN interface, e.g. vcan0")->type_name("IFACE");
  auto* seq_opt =
      app.add_option("--seqpacket", seq_path, "Listen on a named seqpacket socket")->type_name("PATH");
  auto* fd_opt = app.add_option("--seqpacket-fd", seq_fd, "Serve an inherited seqpacket socket")
                     ->type_name("N")
                     ->check(CLI::Range(0, 1 << 20).description(""));
  can_opt->excludes(seq_opt)->excludes(fd_opt);
  seq_opt->excludes(fd_opt);
  auto* lock_opt =
      app.add_flag("--lockstep", lockstep, "One plant period per command (overrides can.timing)");
  app.add_flag("--realtime", realtime, "Plant periods on the real clock (overrides can.timing)")
      ->excludes(lock_opt);
  app.add_option("--duration", duration_s, "Stop after S seconds (default: run until SIGINT/SIGTERM)")
      ->type_name("S")
      ->check(CLI::PositiveNumber.description(""));
  app.add_option("--rt-priority", rt_priority, "Run under SCHED_FIFO at this priority, memory locked")
      ->type_name("N")
      ->check(CLI::Range(1, 99).description(""));
  app.add_flag("--quiet", quiet, "No start-up line on stdout");
  cli::add_log_level(app, log_level);
  if (const auto code = cli::parse(app, argc, argv)) return *code;
  log::set_level(log::pick_level(log_level, "info"));
  const int timing = lockstep ? 0 : realtime ? 1 : -1;  // -1: from the file

  config::SystemConfig cfg;
  try {
    cfg = config::load_system_config(config_file);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 2;
  }
  log::set_level(log::pick_level(log_level, cfg.log_level));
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
    // The main thread serves the node; threads started after this inherit its policy.
    base::name_thread(pthread_self(), "aero2-plant");
    if (const auto refused = base::set_fifo_priority(pthread_self(), rt_priority)) {
      spdlog::warn("{}; running without", *refused);
    } else if (const auto unlocked = base::lock_all_memory()) {
      spdlog::warn("{}", *unlocked);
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
        spdlog::error("{} failed: {}", link->describe(), strerrordesc_np(link->last_error()));
        rc = 1;
      }
    }
  } catch (const hal::CanLinkError& e) {
    spdlog::error("{}", e.what());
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
