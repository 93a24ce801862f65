// The one place where a program's main() turns what its body throws into an exit code and a log line, so
// that every aero2 program answers the same way (the exit codes each --help lists):
//   ConfigError (a configuration or sweep file: "file:line:col: key: ...") -> 2, usage or configuration;
//   std::invalid_argument, when ProgramExits::invalid_argument_is_usage (aero2d's bad command line) -> 2;
//   any other std::exception -> 1, logged as an error (or as "fault: ..." at critical, for aero2d, whose
//   every other failure is a fault of the plant).
// Not real-time code: it logs (after aero2::log::init).
#pragma once

#include <functional>

namespace aero2::config {

struct ProgramExits {
  int usage = 2;    // ConfigError (and std::invalid_argument when invalid_argument_is_usage)
  int failure = 1;  // any other std::exception
  bool invalid_argument_is_usage = false;
  bool failure_is_fault = false;  // log "fault: <what>" at critical instead of "<what>" at error
};

// Runs body and returns what it returns; what it throws becomes the exit code above (logged). Anything that
// is not a std::exception propagates.
int run_program(const std::function<int()>& body, const ProgramExits& exits = {});

}  // namespace aero2::config
