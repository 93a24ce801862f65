// config::run_program: the programs' one error-to-exit-code block (config/include/aero2/config/
// program_exit.hpp). The programs' own exit codes are checked end to end by tests/test_cli_help.cpp,
// test_config.cpp and test_sweep.cpp; this checks the mapping itself.
#include <catch2/catch.hpp>
#include <stdexcept>

#include "aero2/config/config_node.hpp"
#include "aero2/config/program_exit.hpp"

using aero2::config::ConfigError;
using aero2::config::ProgramExits;
using aero2::config::run_program;

TEST_CASE("run_program returns the body's code and maps what it throws", "[config][exit]") {
  CHECK(run_program([] { return 3; }) == 3);
  CHECK(run_program([]() -> int { throw ConfigError("f.yaml:1:1: key: bad"); }) == 2);
  CHECK(run_program([]() -> int { throw std::runtime_error("disk full"); }) == 1);
  CHECK(run_program([]() -> int { throw std::invalid_argument("bad"); }) == 1);

  const ProgramExits daemon{
      .usage = 2, .failure = 1, .invalid_argument_is_usage = true, .failure_is_fault = true};
  CHECK(run_program([]() -> int { throw std::invalid_argument("bad"); }, daemon) == 2);
  CHECK(run_program([]() -> int { throw ConfigError("f.yaml:1:1: key: bad"); }, daemon) == 2);
  CHECK(run_program([]() -> int { throw std::runtime_error("lost the plant"); }, daemon) == 1);

  const ProgramExits other{.usage = 5, .failure = 6};
  CHECK(run_program([]() -> int { throw ConfigError("x"); }, other) == 5);
  CHECK(run_program([]() -> int { throw std::logic_error("y"); }, other) == 6);
}
