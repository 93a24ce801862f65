// The ground layer's two set-up helpers (base/): the one logger (levels, the journal check, log.level; the
// programs' stderr format and --log-level are in test_cli_help.cpp) and the one RT-thread helper (names,
// refusals explained).
#include <pthread.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <cmath>
#include <cstdio>
#include <string>

#include "aero2/base/display_number.hpp"
#include "aero2/base/log.hpp"
#include "aero2/base/rt_thread.hpp"
#include "aero2/config/config_node.hpp"
#include "aero2/system/system_config.hpp"

namespace {

// Sets or clears an environment variable for the scope, restoring it after.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const char* value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    had_ = std::getenv(name) != nullptr;
    if (value != nullptr) {
      ::setenv(name, value, 1);
    } else {
      ::unsetenv(name);
    }
  }
  ~ScopedEnv() {
    if (had_) {
      ::setenv(name_, old_.c_str(), 1);
    } else {
      ::unsetenv(name_);
    }
  }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  const char* name_;
  std::string old_;
  bool had_ = false;
};

}  // namespace

TEST_CASE("log levels: the names of --log-level and log.level, and which one wins", "[log]") {
  using aero2::log::parse_level;
  using aero2::log::pick_level;
  CHECK(parse_level("trace") == spdlog::level::trace);
  CHECK(parse_level("warning") == spdlog::level::warn);
  CHECK(parse_level("off") == spdlog::level::off);
  CHECK_FALSE(parse_level("warn").has_value());  // one spelling, the one the docs and the journal use
  CHECK_FALSE(parse_level("").has_value());
  CHECK(pick_level("", "error") == spdlog::level::err);         // the configuration's when no option
  CHECK(pick_level("debug", "error") == spdlog::level::debug);  // the command line wins
  CHECK(pick_level("", "") == spdlog::level::info);
}

TEST_CASE("log: the journal is used only when stderr is the stream $JOURNAL_STREAM names", "[log]") {
  struct stat st {};
  REQUIRE(::fstat(2, &st) == 0);
  const std::string mine = std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino);
  {
    ScopedEnv env("JOURNAL_STREAM", nullptr);
    ScopedEnv inv("INVOCATION_ID", "0123456789abcdef0123456789abcdef");  // a unit, stderr not the journal
    CHECK_FALSE(aero2::log::stderr_is_journal());
  }
  {
    ScopedEnv env("JOURNAL_STREAM",
                  (std::to_string(st.st_dev) + ":" + std::to_string(st.st_ino + 1)).c_str());
    CHECK_FALSE(aero2::log::stderr_is_journal());  // stderr was redirected after systemd set it up
  }
  {
    ScopedEnv env("JOURNAL_STREAM", "garbage");
    CHECK_FALSE(aero2::log::stderr_is_journal());
  }
  {
    ScopedEnv env("JOURNAL_STREAM", mine.c_str());
    CHECK(aero2::log::stderr_is_journal());
  }
}

TEST_CASE("log.level is a checked key with file and line", "[log][config]") {
  const auto ok = aero2::config::load_system_config_string("log:\n  level: warning\n", "test.yaml");
  CHECK(ok.log_level == "warning");
  CHECK(aero2::config::load_system_config_string("", "test.yaml").log_level == "info");
  CHECK_THROWS_WITH(aero2::config::load_system_config_string("log:\n  level: loud\n", "test.yaml"),
                    Catch::Contains("test.yaml:2:10: log.level: must be one of trace, debug, info, warning, "
                                    "error, critical, off, got 'loud'"));
  CHECK_THROWS_WITH(aero2::config::load_system_config_string("log:\n  levle: debug\n", "test.yaml"),
                    Catch::Contains("test.yaml:2:3: log.levle: unknown key"));
}

TEST_CASE("rt_thread: names are cut to the kernel's 15 characters, refusals are explained", "[realtime]") {
  aero2::base::name_thread(pthread_self(), "aero2-a-very-long-thread-name");
  char name[32] = {};
  REQUIRE(pthread_getname_np(pthread_self(), name, sizeof name) == 0);
  CHECK(std::string(name) == "aero2-a-very-lo");
  aero2::base::name_thread(pthread_self(), "aero2_tests");

  const auto cpu = aero2::base::pin_to_cpu(pthread_self(), 4000);
  REQUIRE(cpu.has_value());
  CHECK_THAT(*cpu,
             Catch::StartsWith("CPU affinity to CPU 4000 refused (") && Catch::Contains("CPUs online)"));

  const auto prio = aero2::base::set_fifo_priority(pthread_self(), 500);
  REQUIRE(prio.has_value());
  CHECK_THAT(*prio, Catch::StartsWith("SCHED_FIFO priority 500 refused (") &&
                        Catch::Contains("priority outside the SCHED_FIFO range 1..99"));
  CHECK_FALSE(aero2::base::try_set_fifo_priority(pthread_self(), 0));  // 0 is not a FIFO priority
  aero2::base::set_time_shared(pthread_self());
  int policy = -1;
  sched_param sp{};
  REQUIRE(pthread_getschedparam(pthread_self(), &policy, &sp) == 0);
  CHECK(policy == SCHED_OTHER);

  CHECK_FALSE(aero2::base::keep_off_cpu(pthread_self(), -1).has_value());    // no loop CPU: nothing to do
  CHECK_FALSE(aero2::base::keep_off_cpu(pthread_self(), 4000).has_value());  // not online: the loop says so
}

TEST_CASE("display_number: what rounds to zero at the decimals shown is shown as 0, never -0", "[base]") {
  char text[32];
  const auto shown = [&](double v, int decimals) {
    (void)std::snprintf(text, sizeof text, "%.*f", decimals, aero2::display_number(v, decimals));
    return std::string(text);
  };
  CHECK(shown(-0.001, 2) == "0.00");  // issue 25 item 12: "-0.00" in the table, status and metrics
  CHECK(shown(-0.0, 2) == "0.00");
  CHECK(shown(-0.004999, 2) == "0.00");
  CHECK(shown(-0.006, 2) == "-0.01");
  CHECK(shown(0.001, 2) == "0.00");
  CHECK(shown(-0.4, 0) == "0");
  CHECK(std::signbit(aero2::display_number(-0.0)) == false);
  CHECK(aero2::display_number(-1e-9) == -1e-9);  // %g shows it: only the zero's sign goes
  CHECK(std::isnan(aero2::display_number(std::nan(""), 2)));
}
