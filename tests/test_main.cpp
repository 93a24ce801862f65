// The one translation unit that provides Catch2's main().
#define CATCH_CONFIG_MAIN
#include <stdlib.h>

#include <catch2/catch.hpp>
#include <filesystem>
#include <system_error>

namespace {

// Every aero2d a test starts keeps its run state (last fault, crash marker: docs/daemon.md) in
// $STATE_DIRECTORY unless its configuration names daemon.state_directory: one fresh folder per test process,
// so that no test writes /var/lib/aero2 and a daemon killed by one test cannot make another start disarmed.
struct TestStateDirectory {
  std::filesystem::path path;
  TestStateDirectory() {
    char tmpl[] = "/tmp/aero2-test-state-XXXXXX";
    if (::mkdtemp(tmpl) != nullptr) {
      path = tmpl;
      ::setenv("STATE_DIRECTORY", tmpl, 1);
    }
  }
  ~TestStateDirectory() {
    std::error_code ec;
    if (!path.empty()) std::filesystem::remove_all(path, ec);
  }
} g_test_state_directory;

}  // namespace
