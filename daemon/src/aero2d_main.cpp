// aero2d: the real-time daemon that owns the plant (docs/daemon.md).
//
//   aero2d --config FILE [--control-socket PATH] [--telemetry HOST:PORT] [--duration SECONDS]
#include <sys/signalfd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include "aero2/base/log.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/daemon/plant_service.hpp"
#include "aero2/system/system_config.hpp"

namespace {

void usage(std::FILE* out) {
  std::fprintf(
      out,
      "usage: aero2d --config FILE [--control-socket PATH] [--telemetry HOST:PORT] [--duration SECONDS]\n"
      "              [--log-level LEVEL]\n"
      "Runs the configured controller on the configured backend in real time, streams telemetry over\n"
      "UDP, serves the control socket. SIGTERM/SIGINT stop it with 0 V commanded and amplifiers off.\n"
      "Exit codes: 0 requested stop, 1 fault, 2 usage or configuration error, 3 recording lost samples.\n");
}

}  // namespace

int main(int argc, char** argv) {
  using aero2::daemon::kExitFault;
  using aero2::daemon::kExitUsage;
  aero2::log::init("aero2d");  // the journal under systemd, stderr otherwise
  std::string log_level;
  // Block the stop signals before any thread exists, so that every thread inherits the mask and they are
  // only ever delivered to the signalfd the main thread reads: no work in signal handlers.
  sigset_t stop_signals;
  sigemptyset(&stop_signals);
  sigaddset(&stop_signals, SIGTERM);
  sigaddset(&stop_signals, SIGINT);
  sigaddset(&stop_signals, SIGHUP);
  pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);
  const int signal_fd = signalfd(-1, &stop_signals, SFD_CLOEXEC);
  if (signal_fd < 0) {
    std::fprintf(stderr, "aero2d: signalfd: %s\n", std::strerror(errno));
    return kExitFault;
  }

  std::string config_file;
  aero2::daemon::ServiceOptions options;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "aero2d: %s needs a value\n", arg.c_str());
        std::exit(kExitUsage);
      }
      return argv[++i];
    };
    if (arg == "--config") {
      config_file = value();
    } else if (arg == "--control-socket") {
      options.control_socket = value();
    } else if (arg == "--telemetry") {
      options.telemetry = value();
    } else if (arg == "--duration") {
      const std::string v = value();
      char* end = nullptr;
      const double d = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0') {
        std::fprintf(stderr, "aero2d: --duration: expected seconds, got '%s'\n", v.c_str());
        return kExitUsage;
      }
      options.duration_s = d;
    } else if (arg == "--log-level") {
      log_level = value();
      if (!aero2::log::parse_level(log_level)) {
        std::fprintf(stderr,
                     "aero2d: --log-level: expected trace, debug, info, warning, error, critical or off\n");
        return kExitUsage;
      }
    } else if (arg == "--help" || arg == "-h") {
      usage(stdout);
      return 0;
    } else {
      std::fprintf(stderr, "aero2d: unknown argument '%s'\n", arg.c_str());
      usage(stderr);
      return kExitUsage;
    }
  }
  if (config_file.empty()) {
    usage(stderr);
    return kExitUsage;
  }

  try {
    aero2::log::set_level(aero2::log::pick_level(log_level, "info"));
    auto config = aero2::config::load_system_config(config_file);
    aero2::log::set_level(aero2::log::pick_level(log_level, config.log_level));
    aero2::daemon::PlantService service(std::move(config), options);
    return service.run(signal_fd);
  } catch (const aero2::config::ConfigError& e) {
    std::fprintf(stderr, "%s\n", e.what());
    return kExitUsage;
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "aero2d: %s\n", e.what());
    return kExitUsage;
  } catch (const std::exception& e) {
    // Every object that touched the plant has been destroyed on the way here: the loop thread joined,
    // the backend guard has commanded 0 V and disabled the amplifiers.
    std::fprintf(stderr, "aero2d: fault: %s\n", e.what());
    return kExitFault;
  }
}
