// aero2d: the real-time daemon that owns the plant (docs/daemon.md).
//
// Exit codes: kExit* in plant_service.hpp (0 requested stop, 1 fault, 2 usage or configuration error,
// 3 recording lost samples, 4 backend unavailable).
#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <sys/signalfd.h>

#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <string>

#include "aero2/base/log.hpp"
#include "aero2/cli/cli.hpp"
#include "aero2/config/program_exit.hpp"
#include "aero2/daemon/plant_service.hpp"
#include "aero2/system/system_config.hpp"

int main(int argc, char** argv) {
  using aero2::daemon::kExitFault;
  using aero2::daemon::kExitUsage;
  aero2::log::init("aero2d");  // the journal under systemd, stderr otherwise
  std::string log_level;

  std::string config_file;
  aero2::daemon::ServiceOptions options;
  CLI::App app{
      "Runs the configured controller on the configured backend in real time, streams telemetry over UDP,\n"
      "serves the control socket. SIGTERM/SIGINT stop it with 0 V commanded and amplifiers off.",
      "aero2d"};
  aero2::cli::configure(app);
  aero2::cli::add_config_option(app, config_file);
  app.add_option("--control-socket", options.control_socket,
                 "Control socket path (overrides control_socket.path)")
      ->type_name("PATH");
  app.add_option("--telemetry", options.telemetry, "Send telemetry to HOST:PORT (enables it)")
      ->type_name("HOST:PORT");
  app.add_option("--duration", options.duration_s, "Stop after this much loop time")
      ->type_name("SECONDS")
      ->check(CLI::Validator(
          [](std::string& v) {
            char* end = nullptr;
            const double d = std::strtod(v.c_str(), &end);
            const bool ok = end != v.c_str() && *end == '\0' && d > 0.0 && std::isfinite(d);
            return ok ? std::string() : "expected a positive number of seconds, got '" + v + "'";
          },
          ""));
  aero2::cli::add_log_level(app, log_level);
  app.footer(
      "Exit codes: 0 requested stop, 1 fault, 2 usage or configuration error, 3 recording lost samples,\n"
      "4 backend unavailable (no SDK, device or interface).");
  if (const auto code = aero2::cli::parse(app, argc, argv)) return *code;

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
    spdlog::critical("signalfd: {}", std::strerror(errno));
    return kExitFault;
  }

  // Any other exception is a fault: every object that touched the plant has been destroyed on the way out
  // of the body, the loop thread joined, the backend guard has commanded 0 V and disabled the amplifiers.
  const aero2::config::ProgramExits exits{.usage = kExitUsage,
                                          .failure = kExitFault,
                                          .invalid_argument_is_usage = true,
                                          .failure_is_fault = true};
  return aero2::config::run_program(
      [&] {
        aero2::log::set_level(aero2::log::pick_level(log_level, "info"));
        auto config = aero2::config::load_system_config(config_file);
        aero2::log::set_level(aero2::log::pick_level(log_level, config.log_level));
        aero2::daemon::PlantService service(std::move(config), options);
        return service.run(signal_fd);
      },
      exits);
}
